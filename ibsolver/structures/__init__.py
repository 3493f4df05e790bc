"""Structures immersed in the fluid: rods (flagella), the rigid body, motors, contacts, the swimmer.

Every function here returns what a structure exerts ON THE FLUID, per marker: forces
[g um s^-2] and torques [g um^2 s^-2] as (N, 3) float64 arrays in the lab frame.
"""

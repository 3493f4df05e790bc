"""ibsolver: micro-swimmers in Stokes flow.

Units throughout: g, µm, s. Forces and torques are those exerted on the fluid.
"""

__version__ = "0.1.0"

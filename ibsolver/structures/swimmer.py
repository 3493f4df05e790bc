"""The swimmer: marker layout, initial state, and the assembly of all forces and torques on the fluid.

Marker layout (owned here; everyone else takes slices from :class:`Layout`):
    [0, n_B)                       body markers X^B (fluid copy)
    [n_B + n M, n_B + (n+1) M)     points of flagellum n = 0 .. n_F-1, base (motor) first

State arrays
------------
X  (N, 3)          all marker positions [um], N = n_B + n_F M
D  (n_F, M, 3, 3)  flagellar triads (rows = directors D^1, D^2, D^3)
C  (3,)            body centroid of the rigid copy [um];  R (3, 3) body rotation (body -> lab)

Body frame: capsule axis e_z, flagellated pole at z < 0; the body-first direction is R e_z.

:func:`forces_on_fluid` returns (G, T) (N, 3): force [g um s^-2] and torque [g um^2 s^-2] exerted
ON THE FLUID at every marker, after solving the body balance for (C, R). Their sums (force, and
torque about the origin including X x G) vanish to round-off (tests/test_swimmer.py), except
for the steric contact with a wall of the fluid (:func:`with_walls`): an external force, whose
total on the fluid is the ForceReport's ``f_wall`` (tests/test_wall_contact.py).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ibsolver import geometry
from ibsolver.params import SwimmerParams
from ibsolver.structures import body, contact, motor, rod

Array = NDArray[np.float64]

__all__ = ["Layout", "SwimmerModel", "build_model", "initial_pose", "initial_state", "forces_on_fluid",
           "ForceReport", "net_force_torque", "total_energy", "with_walls"]


@dataclass(frozen=True)
class Layout:
    """Marker layout: n_body body markers, then n_flagella blocks of n_points points."""

    n_body: int
    n_flagella: int
    n_points: int

    @property
    def n_markers(self) -> int:
        return self.n_body + self.n_flagella * self.n_points

    @property
    def body(self) -> slice:
        return slice(0, self.n_body)

    @property
    def flagella(self) -> slice:
        return slice(self.n_body, self.n_markers)

    def flagellum(self, n: int) -> slice:
        a = self.n_body + n * self.n_points
        return slice(a, a + self.n_points)

    def base_index(self, n: int) -> int:
        """Index of flagellum n's first (motor) point in the marker arrays."""
        return self.n_body + n * self.n_points


@dataclass(frozen=True, eq=False)
class SwimmerModel:
    """Everything fixed about one swimmer, derived once from SwimmerParams.

    Z (n_B, 3) body reference markers (sum 0); ZF, E_ref (n_F, 3) attachment points and outward
    normals in the body frame; rod: RodParams shared by the identical flagella; eps (N,) blob
    width per marker [um]."""

    params: SwimmerParams
    layout: Layout
    Z: Array
    ZF: Array
    E_ref: Array
    rod: rod.RodParams
    eps: Array
    repulsion: contact.RepulsionParams


def build_model(params: SwimmerParams) -> SwimmerModel:
    """Build the fixed geometry and per-half-point rod parameters from ``params``."""
    bp, fp, ap = params.body, params.flagellum, params.attachment
    Z = geometry.capsule_markers(bp.length, bp.radius, bp.spacing)
    ZF, E = geometry.attachment_layout(bp.length, bp.radius, params.n_flagella,
                                       placement=ap.placement, polar_angle_deg=ap.polar_angle_deg,
                                       azimuth0_deg=ap.azimuth0_deg, base_spacing=ap.base_spacing)
    M = fp.n_points
    s_half = (np.arange(M - 1) + 0.5) * fp.ds
    hook = s_half < fp.hook_length
    a = np.where(hook[:, None], [fp.bend_hook, fp.bend_hook, fp.twist_hook],
                 [fp.bend_filament, fp.bend_filament, fp.twist_filament])
    b = np.tile([fp.shear, fp.shear, fp.stretch], (M - 1, 1))
    if fp.intrinsic == "reference":
        # the strains of the discrete reference flagellum itself (ramp included): t = 0 is
        # stress-free and the rest shape's helix axis continues the hook
        kappa = rod.strains(*reference_flagellum(fp, np.zeros(3), np.array([0.0, 0.0, 1.0])),
                            fp.ds)[1]
    else:
        kap = np.asarray(geometry.helix_strains(fp.helix_radius, fp.pitch, fp.handedness))
        kappa = np.where(hook[:, None], 0.0, kap[None, :])
    rp = rod.RodParams(fp.ds, a, b, kappa)
    layout = Layout(Z.shape[0], params.n_flagella, M)
    eps = np.concatenate([np.full(layout.n_body, bp.eps), np.full(params.n_flagella * M, fp.eps)])
    rc = params.repulsion
    n_ex = int(np.ceil(rc.range / fp.ds)) + 1
    rep = contact.RepulsionParams(rc.strength, rc.range, n_ex, rc.body_skip)
    return SwimmerModel(params, layout, Z, ZF, E, rp, eps, rep)


def with_walls(model: SwimmerModel, walls: tuple[float, ...]) -> SwimmerModel:
    """The model whose markers are repelled from the no-slip walls ``walls`` (the heights of the
    fluid solver's ``Domain.walls``) by the repulsion's law (contact.wall_forces); () none."""
    walls = tuple(float(w) for w in walls)
    if walls == model.repulsion.walls:
        return model
    return dataclasses.replace(model, repulsion=dataclasses.replace(model.repulsion, walls=walls))


def initial_pose(sp: Any) -> tuple[Array, Array]:
    """(C, R) at t = 0 from SwimmerParams' position, orientation (body axis) and roll [deg]:
    R = rotation_taking(e_z, orientation) · R_z(roll) (roll turns the flagella about the axis)."""
    a = np.radians(sp.roll)
    Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    R = geometry.rotation_taking(np.array([0.0, 0.0, 1.0]), np.asarray(sp.orientation)) @ Rz
    return np.asarray(sp.position, float), R


def initial_state(model: SwimmerModel, C: Array | None = None, R: Array | None = None
                  ) -> tuple[Array, Array, Array, Array]:
    """(X, D, C, R) at t = 0: body markers on the rigid copy, flagella from
    :func:`reference_flagellum` at their attachment points, normal to the surface."""
    C = np.zeros(3) if C is None else np.asarray(C, float)
    R = np.eye(3) if R is None else np.asarray(R, float)
    lay, fp = model.layout, model.params.flagellum
    X = np.empty((lay.n_markers, 3))
    X[lay.body] = body.rigid_positions(C, R, model.Z)
    D = np.empty((lay.n_flagella, lay.n_points, 3, 3))
    for n in range(lay.n_flagella):
        Xn, Dn = reference_flagellum(fp, C + R @ model.ZF[n], R @ model.E_ref[n],
                                     R @ np.array([1.0, 0.0, 0.0]))
        X[lay.flagellum(n)] = Xn
        D[n] = Dn
    return X, D, C, R


def reference_flagellum(fp: Any, base: Array, normal: Array, phase_axis: Array | None = None
                        ) -> tuple[Array, Array]:
    """The reference flagellum (X (M, 3), D (M, 3, 3)) of FlagellumParams ``fp`` at ``base``,
    leaving along ``normal``: triads of :func:`ibsolver.geometry.flagellum_shape`; with
    ``fp.intrinsic == "reference"`` its points follow the half-point tangents
    (:func:`rod.stress_free_positions`, within O(ds^2) of the continuous curve), so that the
    discrete shear and stretch strains vanish and, with kappa = its bend-twist strains, the
    rod is exactly stress-free; with "step", the points of the continuous curve as before."""
    X, D = geometry.flagellum_shape(
        base, normal, hook_length=fp.hook_length, filament_length=fp.filament_length,
        radius=fp.helix_radius, pitch=fp.pitch, ramp_c=fp.ramp_c, handedness=fp.handedness,
        ds=fp.ds, phase_axis=phase_axis)
    if fp.intrinsic == "reference":
        X = rod.stress_free_positions(base, D, fp.ds)
    return X, D


@dataclass(frozen=True)
class ForceReport:
    """What one force evaluation found: the solved body pose, the motor torques and the
    attachment loads (rod side), the rigid solve's iteration count; f_wall, q_wall (3,) the
    total force and torque (about the origin) of the wall contact on the fluid (None when the
    fluid has no wall)."""

    C: Array
    R: Array
    tau: Array          # (n_F,) motor torques [g um^2 s^-2]
    f_attach: Array     # (n_F, 3) attachment force on each rod's first point
    n_attach: Array     # (n_F, 3) attachment torque on each rod's first point
    rigid_iterations: int
    f_wall: Array | None = None
    q_wall: Array | None = None


def forces_on_fluid(model: SwimmerModel, X: Array, D: Array, t: float, C_guess: Array,
                    R_guess: Array) -> tuple[Array, Array, ForceReport]:
    """All forces G and torques T (N, 3) on the fluid at the markers, at time t [s].

    Order: rod elasticity, steric repulsion (pairs, then the walls), then the body balance (solved for C, R with the
    attachment and motor reactions that depend on them), then the rod-side attachment and motor
    terms at the solved pose. (C_guess, R_guess): start of the rigid solve (the last pose).
    """
    lay, p = model.layout, model.params
    G = np.zeros((lay.n_markers, 3))
    T = np.zeros((lay.n_markers, 3))
    for n in range(lay.n_flagella):
        sl = lay.flagellum(n)
        G[sl], T[sl] = rod.forces_and_torques(X[sl], D[n], model.rod)
    XB = X[lay.body]
    if lay.n_flagella and model.repulsion.strength > 0:
        GF, GB = contact.repulsion_forces(
            X[lay.flagella], lay.n_points, XB, model.repulsion, body_center=C_guess,
            body_axis=R_guess[:, 2], body_half_length=0.5 * p.body.length - p.body.radius,
            body_radius=p.body.radius)
        G[lay.flagella] += GF
        G[lay.body] += GB
    f_wall = q_wall = None
    if model.repulsion.walls:
        # on every marker; the body's markers pass it to the fluid as they do GB (the rigid copy
        # follows them through its springs), so the rigid solve below is unchanged
        Gw = contact.wall_forces(X, model.repulsion)
        G += Gw
        f_wall, q_wall = net_force_torque(X, Gw, np.zeros_like(Gw))
    base = [lay.base_index(n) for n in range(lay.n_flagella)]
    X0 = X[base]
    D3 = D[:, 0, 2, :]
    tau = np.array([p.motors[n](t) for n in range(lay.n_flagella)])
    beta, gamma = p.attachment.beta, p.attachment.gamma

    anchors = body.AnchorLoad(model.ZF, model.E_ref, X0, D3, tau, beta, gamma)
    C, R, info = body.solve_rigid(XB, model.Z, p.body.alpha, C_guess, R_guess, anchors=anchors)
    G[lay.body] -= body.spring_forces(XB, C, R, model.Z, p.body.alpha)
    YF, f_hat, n_hat, t_motor = attachment_and_motor(C, R, model.ZF, model.E_ref, X0, D3, tau,
                                                     beta, gamma)
    G[base] += f_hat
    T[base] += n_hat + t_motor
    return G, T, ForceReport(C, R, tau, f_hat, n_hat, info.iterations, f_wall, q_wall)


def attachment_and_motor(C: Array, R: Array, ZF: Array, E_ref: Array, X0: Array, D3: Array,
                         tau: Array, beta: float, gamma: float):
    """Rod-side attachment and motor terms at body pose (C, R): (Y^F, f_hat, n_hat, motor torque),
    each (n_F, 3) (contact.attachment, motor.motor_torque_on_rod; the body's side of both is
    body.AnchorLoad)."""
    YF = C + ZF @ R.T
    E = E_ref @ R.T
    f_hat, n_hat = contact.attachment(X0, D3, YF, E, beta, gamma)
    return YF, f_hat, n_hat, motor.motor_torque_on_rod(np.ascontiguousarray(tau)[:, None], E)


def net_force_torque(X: Array, G: Array, T: Array) -> tuple[Array, Array]:
    """Total force (3,) and total torque about the origin (3,) exerted on the fluid."""
    return G.sum(axis=0), (np.cross(X, G) + T).sum(axis=0)


def total_energy(model: SwimmerModel, X: Array, D: Array) -> list[rod.RodEnergy]:
    """Elastic energy of each flagellum (per flagellum, not summed) [g um^2 s^-2]."""
    lay = model.layout
    return [rod.elastic_energy(X[lay.flagellum(n)], D[n], model.rod) for n in range(lay.n_flagella)]

"""eVTOL parameters read from the compiled MJCF: mass, inertia, rotors, thrust limits, drag, allocation matrix.

Every number comes from the model (``assets/evtol.xml``): the geoms give mass and inertia, the rotor actuators
give positions, axes, limits, yaw coefficients and the motor time constant, the custom numeric ``drag_area``
gives C_d*A, the optional numerics ``rotor_radius``, ``rotor_solidity`` and ``rotor_tip_speed`` the rotor power
model's geometry.  Nothing is written twice in Python.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from aam_mujoco.util import paths

__all__ = ["AIR_DENSITY", "AssetError", "VehicleParams", "load_vehicle_spec", "load_vehicle", "read_vehicle",
           "DRAG_AREA", "quat_from_matrices", "checked_vehicle_states"]

AIR_DENSITY = 1.225
"""Air density rho in kg/m^3 (ISA sea level), used by the wind drag F = -1/2 rho C_d A |v - w| (v - w)."""

DRAG_AREA = "drag_area"
"""Name of the ``<custom><numeric>`` element that holds the vehicle's drag area C_d*A in m^2."""

_FILTER_TYPES = (int(mujoco.mjtDyn.mjDYN_FILTER), int(mujoco.mjtDyn.mjDYN_FILTEREXACT))


class AssetError(ValueError):
    """A vehicle asset that is missing, malformed, or lacks what the controller needs."""


@dataclass(frozen=True, eq=False)
class VehicleParams:
    """What the controller needs to know about one eVTOL, in its body frame with the origin at the CoM.

    Arrays are read-only.  ``allocation`` maps rotor thrusts (R,) to the wrench [F_z, tau_x, tau_y, tau_z]
    about the CoM; ``allocation_pinv`` is its Moore-Penrose inverse (R,4).
    """

    mass: float                      # kg, whole vehicle subtree
    inertia: np.ndarray              # (3,) diagonal of the inertia tensor about the CoM, body axes, kg m^2
    inertia_matrix: np.ndarray       # (3,3) the full tensor (off-diagonals vanish for a symmetric airframe)
    com: np.ndarray                  # (3,) CoM in the root body's frame (zero for the shipped asset)
    rotor_positions: np.ndarray      # (R,3) rotor hubs relative to the CoM, body frame, m
    rotor_axes: np.ndarray           # (R,3) unit thrust directions, body frame
    thrust_min: np.ndarray           # (R,) N
    thrust_max: np.ndarray           # (R,) N
    yaw_coefficients: np.ndarray     # (R,) reaction torque about the rotor axis per newton of thrust, m
    motor_time_constant: float       # s, first-order lag of the rotor thrust (0 if the actuators have no filter)
    allocation: np.ndarray           # (4,R)
    allocation_pinv: np.ndarray      # (R,4)
    drag_area: float                 # C_d*A, m^2
    gravity: float                   # magnitude of the model's gravity, m/s^2 (along -z)
    bounding_radius: float           # radius about the CoM of a sphere enclosing every collision geom, m
    body: str                        # name of the vehicle's root body
    actuators: tuple[str, ...]       # rotor actuator names, in allocation order
    rotor_radius: float = 0.0        # m, each rotor's disc radius (numeric "rotor_radius"; 0: not given)
    rotor_solidity: float = 0.0      # blade area / disc area (numeric "rotor_solidity")
    rotor_tip_speed: float = 0.0     # m/s, Omega R in hover (numeric "rotor_tip_speed")

    @property
    def rotor_count(self) -> int:
        """Number of rotors R."""
        return int(self.thrust_max.shape[0])

    @property
    def weight(self) -> float:
        """Weight m*g in newtons."""
        return self.mass * self.gravity

    @property
    def thrust_to_weight(self) -> float:
        """Sum of the rotors' maximum thrusts over the weight."""
        return float(self.thrust_max.sum()) / self.weight


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def load_vehicle_spec(path: str | Path | None = None) -> mujoco.MjSpec:
    """Parse the vehicle MJCF (default ``assets/evtol.xml``) into an MjSpec; errors name the file and the cause."""
    path = Path(path) if path is not None else paths.asset("evtol.xml")
    if not path.is_file():
        raise AssetError(f"eVTOL asset {path}: file not found")
    try:
        return mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # mujoco raises ValueError with the parser's message
        raise AssetError(f"eVTOL asset {path}: cannot parse the MJCF: {exc}") from exc


def load_vehicle(path: str | Path | None = None) -> tuple[mujoco.MjModel, VehicleParams]:
    """Compile the vehicle asset on its own and read its parameters (errors name the file and the cause)."""
    spec = load_vehicle_spec(path)
    source = str(path if path is not None else paths.asset("evtol.xml"))
    try:
        model = spec.compile()
    except Exception as exc:
        raise AssetError(f"eVTOL asset {source}: does not compile: {exc}") from exc
    return model, read_vehicle(model, "", source=source)


def _root_body(model: mujoco.MjModel, prefix: str, where: str) -> int:
    """The vehicle's root body: a child of the world with a free joint whose name starts with ``prefix``."""
    candidates = []
    for b in range(1, model.nbody):
        if model.body_parentid[b] != 0 or not model.body(b).name.startswith(prefix):
            continue
        adr, num = model.body_jntadr[b], model.body_jntnum[b]
        if num >= 1 and model.jnt_type[adr] == mujoco.mjtJoint.mjJNT_FREE:
            candidates.append(b)
    if not candidates:
        raise AssetError(f"{where}: no free-flying body whose name starts with {prefix!r} (the vehicle's root body "
                         f"must be a child of the world with a <freejoint>)")
    if len(candidates) > 1:
        names = ", ".join(model.body(b).name for b in candidates[:4])
        raise AssetError(f"{where}: several free bodies start with {prefix!r} ({names}, ...): give the vehicle's "
                         f"prefix, e.g. 'evtol0/'")
    return candidates[0]


def _mass_properties(model: mujoco.MjModel, data: mujoco.MjData, root: int, bodies: np.ndarray,
                     where: str) -> tuple[float, np.ndarray, np.ndarray]:
    """Composite mass, CoM (root frame) and inertia tensor about the CoM (root axes) of the rigid subtree."""
    rot_root = data.xmat[root].reshape(3, 3)
    pos_root = data.xpos[root]
    masses = model.body_mass[bodies]
    mass = float(masses.sum())
    if not mass > 0.0:
        raise AssetError(f"{where}: the vehicle has no mass (give its geoms a mass or a density)")
    com_b = (data.xipos[bodies] - pos_root) @ rot_root                       # (B,3)
    com = masses @ com_b / mass
    rot_b = np.einsum("ji,bjk->bik", rot_root, data.ximat[bodies].reshape(-1, 3, 3))
    inertia = np.einsum("bij,bj,bkj->ik", rot_b, model.body_inertia[bodies], rot_b)
    offset = com_b - com
    inertia += (masses * np.einsum("bi,bi->b", offset, offset)).sum() * np.eye(3)
    inertia -= np.einsum("b,bi,bj->ij", masses, offset, offset)
    return mass, com, inertia


def _rotor_actuators(model: mujoco.MjModel, on_vehicle: np.ndarray, where: str) -> tuple[np.ndarray, tuple[str, ...]]:
    """Ids and names of the site actuators on the vehicle's bodies that map ctrl to newtons along the site's z."""
    site_tr = model.actuator_trntype == mujoco.mjtTrn.mjTRN_SITE
    act_ids = np.flatnonzero(site_tr & on_vehicle[model.site_bodyid[np.where(site_tr, model.actuator_trnid[:, 0], 0)]])
    if act_ids.size == 0:
        raise AssetError(f"{where}: no rotors (the asset needs <general> or <motor> actuators with site= on the "
                         f"vehicle's body, one per rotor)")
    names = tuple(model.actuator(int(a)).name for a in act_ids)
    gear = model.actuator_gear[act_ids]
    bad = np.flatnonzero(np.any(np.abs(gear[:, [0, 1, 3, 4]]) > 0.0, axis=1) | (gear[:, 2] != 1.0))
    if bad.size:
        raise AssetError(f"{where}: rotor actuator {names[bad[0]]!r} has gear {gear[bad[0]].tolist()}; a rotor needs "
                         f"gear = [0 0 1 0 0 c_yaw] (thrust along the site's z axis, reaction torque c_yaw per N)")
    fixed = (model.actuator_gaintype[act_ids] == mujoco.mjtGain.mjGAIN_FIXED) & \
            (model.actuator_gainprm[act_ids, 0] == 1.0) & \
            (model.actuator_biastype[act_ids] == mujoco.mjtBias.mjBIAS_NONE)
    if not fixed.all():
        k = int(np.flatnonzero(~fixed)[0])
        raise AssetError(f"{where}: rotor actuator {names[k]!r} must map ctrl to newtons (gaintype fixed, gain 1, "
                         f"no bias)")
    return act_ids, names


def _thrust_limits(model: mujoco.MjModel, act_ids: np.ndarray, names: tuple[str, ...],
                   where: str) -> tuple[np.ndarray, np.ndarray]:
    """The rotors' thrust ranges (lo, hi), N: each rotor needs a limited range with 0 <= lo < hi."""
    limited = model.actuator_ctrllimited[act_ids].astype(bool)
    lo, hi = model.actuator_ctrlrange[act_ids].T
    if not limited.all() or np.any(lo < 0.0) or np.any(hi <= lo):
        k = int(np.flatnonzero(~limited | (lo < 0.0) | (hi <= lo))[0])
        raise AssetError(f"{where}: rotor actuator {names[k]!r} needs a thrust range ctrlrange='min max' with "
                         f"0 <= min < max (got limited={bool(limited[k])}, range {[lo[k], hi[k]]})")
    return lo, hi


def _motor_time_constant(model: mujoco.MjModel, act_ids: np.ndarray, where: str) -> float:
    """The rotors' shared first-order motor lag, s (0 when the actuators have no filter dynamics)."""
    dyn = model.actuator_dyntype[act_ids]
    if np.any(dyn != dyn[0]) or not (dyn[0] == mujoco.mjtDyn.mjDYN_NONE or int(dyn[0]) in _FILTER_TYPES):
        raise AssetError(f"{where}: rotor actuators must all have dyntype 'filter' (motor lag) or none")
    taus = model.actuator_dynprm[act_ids, 0] if int(dyn[0]) in _FILTER_TYPES else np.zeros(act_ids.size)
    if np.any(taus != taus[0]) or taus[0] < 0.0:
        raise AssetError(f"{where}: rotor actuators must share one motor time constant (dynprm), got {taus.tolist()}")
    return float(taus[0])


def _rotor_layout(model: mujoco.MjModel, data: mujoco.MjData, root: int, act_ids: np.ndarray, com: np.ndarray,
                  where: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rotor positions about the CoM, thrust axes, yaw coefficients (body frame) and the (4,R) allocation matrix."""
    rot_root = data.xmat[root].reshape(3, 3)
    pos_root = data.xpos[root]
    sites = model.actuator_trnid[act_ids, 0]
    positions = (data.site_xpos[sites] - pos_root) @ rot_root - com
    axes = np.einsum("ji,sj->si", rot_root, data.site_xmat[sites].reshape(-1, 3, 3)[:, :, 2])
    yaw = model.actuator_gear[act_ids][:, 5].copy()
    torque = np.cross(positions, axes) + yaw[:, None] * axes
    allocation = np.vstack([axes[:, 2], torque.T])
    rank = np.linalg.matrix_rank(allocation)
    if rank < 4:
        raise AssetError(f"{where}: the rotor layout spans only {rank} of the 4 wrench directions "
                         f"[F_z, tau_x, tau_y, tau_z]; the allocation cannot be inverted")
    return positions, axes, yaw, allocation


def _drag_area(model: mujoco.MjModel, prefix: str, where: str) -> float:
    """C_d*A in m^2 from the vehicle's ``<custom><numeric name="drag_area">``."""
    numeric = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, prefix + DRAG_AREA)
    if numeric < 0:
        raise AssetError(f"{where}: missing <custom><numeric name=\"{DRAG_AREA}\" data=\"C_d*A in m^2\"/>")
    drag = model.numeric_data[model.numeric_adr[numeric]: model.numeric_adr[numeric] + model.numeric_size[numeric]]
    if drag.size != 1 or not np.isfinite(drag[0]) or drag[0] < 0.0:
        raise AssetError(f"{where}: numeric {DRAG_AREA!r} must hold one finite value >= 0 (m^2), got {drag.tolist()}")
    return float(drag[0])


def _optional_numeric(model: mujoco.MjModel, prefix: str, name: str, where: str) -> float:
    """One finite value >= 0 from ``<custom><numeric name=...>``, 0.0 when the asset has none."""
    numeric = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, prefix + name)
    if numeric < 0:
        return 0.0
    data = model.numeric_data[model.numeric_adr[numeric]: model.numeric_adr[numeric] + model.numeric_size[numeric]]
    if data.size != 1 or not np.isfinite(data[0]) or data[0] < 0.0:
        raise AssetError(f"{where}: numeric {name!r} must hold one finite value >= 0, got {data.tolist()}")
    return float(data[0])


def _bounding_radius(model: mujoco.MjModel, data: mujoco.MjData, root: int, on_vehicle: np.ndarray, com: np.ndarray,
                     rotor_positions: np.ndarray) -> float:
    """Radius about the CoM of a sphere enclosing the vehicle's collision geoms (its rotor hubs if it has none)."""
    geoms = np.flatnonzero(on_vehicle[model.geom_bodyid] &
                           ((model.geom_contype != 0) | (model.geom_conaffinity != 0)))
    if geoms.size:
        centres = (data.geom_xpos[geoms] - data.xpos[root]) @ data.xmat[root].reshape(3, 3) - com
        return float(np.max(np.linalg.norm(centres, axis=1) + model.geom_rbound[geoms]))
    return float(np.max(np.linalg.norm(rotor_positions, axis=1)))


def read_vehicle(model: mujoco.MjModel, prefix: str = "", source: str | None = None) -> VehicleParams:
    """Read the parameters of the vehicle whose names start with ``prefix`` from a compiled model.

    Mass and inertia are those MuJoCo derived from the geoms (composited over the vehicle's subtree, about its
    CoM); rotors are the site-transmission actuators on the vehicle's bodies, in actuator order.
    """
    where = f"eVTOL model {source}" if source else "eVTOL model"
    if prefix:
        where += f" (prefix {prefix!r})"
    root = _root_body(model, prefix, where)
    bodies = np.flatnonzero(model.body_rootid == root)
    if np.any(model.body_jntnum[bodies[1:]] > 0):
        raise AssetError(f"{where}: the vehicle's child bodies must be rigidly attached (no joints)")
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    mass, com, inertia = _mass_properties(model, data, root, bodies, where)
    on_vehicle = np.zeros(model.nbody, dtype=bool)
    on_vehicle[bodies] = True
    act_ids, names = _rotor_actuators(model, on_vehicle, where)
    lo, hi = _thrust_limits(model, act_ids, names, where)
    tau = _motor_time_constant(model, act_ids, where)
    positions, axes, yaw, allocation = _rotor_layout(model, data, root, act_ids, com, where)
    drag_area = _drag_area(model, prefix, where)
    return VehicleParams(
        mass=mass,
        inertia=_frozen(np.diag(inertia)),
        inertia_matrix=_frozen(inertia),
        com=_frozen(com),
        rotor_positions=_frozen(positions),
        rotor_axes=_frozen(axes),
        thrust_min=_frozen(lo),
        thrust_max=_frozen(hi),
        yaw_coefficients=_frozen(yaw),
        motor_time_constant=tau,
        allocation=_frozen(allocation),
        allocation_pinv=_frozen(np.linalg.pinv(allocation)),
        drag_area=drag_area,
        gravity=float(-model.opt.gravity[2]),
        bounding_radius=_bounding_radius(model, data, root, on_vehicle, com, positions),
        body=model.body(root).name,
        actuators=names,
        rotor_radius=_optional_numeric(model, prefix, "rotor_radius", where),
        rotor_solidity=_optional_numeric(model, prefix, "rotor_solidity", where),
        rotor_tip_speed=_optional_numeric(model, prefix, "rotor_tip_speed", where),
    )


def quat_from_matrices(rot: np.ndarray) -> np.ndarray:
    """(M,4) unit quaternions (w,x,y,z) of rotation matrices (M,3,3), vectorised (Shepperd's method)."""
    m = rot
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    cand = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    k = np.argmax(cand, axis=1)
    q = np.empty((rot.shape[0], 4))
    s = np.sqrt(np.maximum(1.0 + 2.0 * cand[np.arange(rot.shape[0]), k] - tr, 1e-300)) * 2.0   # 4 * |q_k|
    w = k == 0
    q[w] = np.stack([0.25 * s[w], (m[w, 2, 1] - m[w, 1, 2]) / s[w], (m[w, 0, 2] - m[w, 2, 0]) / s[w],
                     (m[w, 1, 0] - m[w, 0, 1]) / s[w]], axis=1)
    x = k == 1
    q[x] = np.stack([(m[x, 2, 1] - m[x, 1, 2]) / s[x], 0.25 * s[x], (m[x, 0, 1] + m[x, 1, 0]) / s[x],
                     (m[x, 0, 2] + m[x, 2, 0]) / s[x]], axis=1)
    y = k == 2
    q[y] = np.stack([(m[y, 0, 2] - m[y, 2, 0]) / s[y], (m[y, 0, 1] + m[y, 1, 0]) / s[y], 0.25 * s[y],
                     (m[y, 1, 2] + m[y, 2, 1]) / s[y]], axis=1)
    z = k == 3
    q[z] = np.stack([(m[z, 1, 0] - m[z, 0, 1]) / s[z], (m[z, 0, 2] + m[z, 2, 0]) / s[z],
                     (m[z, 1, 2] + m[z, 2, 1]) / s[z], 0.25 * s[z]], axis=1)
    q *= np.where(q[:, :1] < 0.0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def checked_vehicle_states(count: int, current_quat: np.ndarray, positions: np.ndarray, velocities: np.ndarray,
                           rotations: np.ndarray | None, angular_velocities: np.ndarray | None
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(positions, velocities, quaternions, angular velocities) for World.set_vehicle_states, validated.

    ``rotations=None`` levels each vehicle keeping the heading of ``current_quat`` (M,4); ``angular_velocities=None``
    gives zeros.  ValueError names the argument that is malformed.
    """
    M = count
    pos = np.asarray(positions, dtype=float)
    vel = np.asarray(velocities, dtype=float)
    for name, arr in (("positions", pos), ("velocities", vel)):
        if arr.shape != (M, 3) or not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be a finite array of shape ({M}, 3), got shape {arr.shape}")
    if rotations is not None:
        rot = np.asarray(rotations, dtype=float)
        if rot.shape != (M, 3, 3) or not np.all(np.isfinite(rot)):
            raise ValueError(f"rotations must be a finite array of shape ({M}, 3, 3), got shape {rot.shape}")
        err = np.abs(np.einsum("nji,njk->nik", rot, rot) - np.eye(3)).max()
        if err > 1e-6 or np.any(np.linalg.det(rot) < 0.0):
            raise ValueError(f"rotations must be proper rotation matrices (R^T R = I, det +1), error {err:.2e}")
        quat = quat_from_matrices(rot)
    else:
        q = current_quat
        yaw = np.arctan2(2.0 * (q[:, 0] * q[:, 3] + q[:, 1] * q[:, 2]), 1.0 - 2.0 * (q[:, 2] ** 2 + q[:, 3] ** 2))
        quat = np.zeros((M, 4))
        quat[:, 0] = np.cos(0.5 * yaw)
        quat[:, 3] = np.sin(0.5 * yaw)
    if angular_velocities is not None:
        w = np.asarray(angular_velocities, dtype=float)
        if w.shape != (M, 3) or not np.all(np.isfinite(w)):
            raise ValueError(f"angular_velocities must be a finite array of shape ({M}, 3), got shape {w.shape}")
    else:
        w = np.zeros((M, 3))
    return pos, vel, quat, w

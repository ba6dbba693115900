"""Robot model files and pytorch-kinematics chains built from them.

The MJCF files in ``models/`` are the single source of truth: MuJoCo loads them as the plant and
:func:`kinematic_chain` builds the pytorch-kinematics chain from the same compiled model.

Compatibility shim: ``pytorch_kinematics`` 0.10.0's MJCF loader looks joint types up in a dict keyed by
``mujoco.mjtJoint`` members and raises ``KeyError`` on mujoco >= 3, where ``MjModel.joint(i).type`` is
a NumPy integer array that does not match those keys. :func:`kinematic_chain` replaces that map (once,
idempotently) by one looked up by integer value and compiles the model with ``MjModel.from_xml_path`` so that ``<include>``
elements resolve relative to the file.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree

import mujoco
import torch

MODELS_DIR = Path(__file__).resolve().parent / "models"


@dataclass(frozen=True)
class RobotSpec:
    """Facts about one model file: the robot's joint names, chain root and a home pose."""

    file: str
    joints: tuple[str, ...]
    root: str
    home: tuple[float, ...]


_PANDA_JOINTS = tuple(f"joint{i}" for i in range(1, 8))
ROBOTS: dict[str, RobotSpec] = {
    "lwr4": RobotSpec("lwr4/lwr4.xml", ("a1", "a2", "e1", "a3", "a4", "a5", "a6"), "base", (0.0,) * 7),
    "panda": RobotSpec("panda/panda.xml", _PANDA_JOINTS, "link0", (0.0, 0.0, 0.0, -1.5708, 0.0, 1.5708, 0.7854)),
    "panda_elbow": RobotSpec("panda_elbow/panda_elbow.xml", _PANDA_JOINTS, "link0", (0.0, 0.2, 0.0, -2.0, 0.0, 2.2, 0.785)),
}


def _spec(name: str) -> RobotSpec:
    if not isinstance(name, str):
        raise TypeError(f"name: expected a model name (str), got {type(name).__name__}")
    if name not in ROBOTS:
        raise ValueError(f"name: unknown model {name!r}; expected one of {sorted(ROBOTS)}")
    return ROBOTS[name]


def model_path(name: str) -> Path:
    """Path of the MJCF file of ``name`` ("lwr4", "panda" or "panda_elbow")."""
    path = MODELS_DIR / _spec(name).file
    if not path.is_file():
        raise FileNotFoundError(f"model file {path} is missing from the installation")
    return path


def robot_spec(name: str) -> RobotSpec:
    """The :class:`RobotSpec` of a named model."""
    return _spec(name)


def model_files(path: Path) -> list[Path]:
    """The MJCF file ``path`` and every file it includes (``<include file="...">``), recursively (each
    resolved relative to the file that includes it), in include order, each once."""
    seen: list[Path] = []

    def visit(f: Path) -> None:
        f = f.resolve()
        if f in seen:
            return
        seen.append(f)
        for node in ElementTree.parse(f).iter("include"):
            visit(f.parent / node.attrib["file"])

    visit(Path(path))
    return seen


def identity(name: str) -> dict[str, object]:
    """What a skill file records of the robot it was learned on (:meth:`pcmp_torch.PCMP.save`): the
    model ``name``, its actuated joints' names and ``model_sha256``, the SHA-256 of the MJCF file and
    every file it includes (:func:`model_files`), so that a changed model is told from the one the
    skill was learned on."""
    digest = hashlib.sha256()
    for f in model_files(model_path(name)):
        digest.update(f.read_bytes())
    return {"robot": name, "joints": list(_spec(name).joints), "model_sha256": digest.hexdigest()}


def load_model(name_or_path: str | Path) -> mujoco.MjModel:
    """Compile a named model or an MJCF file path into a ``mujoco.MjModel``."""
    if isinstance(name_or_path, str) and name_or_path in ROBOTS:
        path = model_path(name_or_path)
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise ValueError(f"name_or_path: {name_or_path!r} is neither a model name {sorted(ROBOTS)} nor an MJCF file")
    return mujoco.MjModel.from_xml_path(str(path))


class _IntKeyJointMap(dict):
    """Joint-type map looked up by the integer value of the key (mujoco enum or NumPy integer)."""

    def __getitem__(self, key):
        return super().__getitem__(int(key))


def _patch_pk_joint_map() -> None:
    import pytorch_kinematics.mjcf as pk_mjcf

    if not isinstance(pk_mjcf.JOINT_TYPE_MAP, _IntKeyJointMap):
        pk_mjcf.JOINT_TYPE_MAP = _IntKeyJointMap({int(k): v for k, v in pk_mjcf.JOINT_TYPE_MAP.items()})


def _chain_spec(name_or_path: str | Path, m: mujoco.MjModel) -> tuple[str, tuple[str, ...]]:
    """Root body and robot joints of a model: from :data:`ROBOTS` for a name or a path to one of the
    installed files, otherwise the actuated hinges (in actuator order, as :class:`~pcmp_torch.sim.MujocoPlant`
    takes them) and the parent body of the first one's body."""
    if isinstance(name_or_path, str) and name_or_path in ROBOTS:
        spec = ROBOTS[name_or_path]
        return spec.root, spec.joints
    resolved = Path(name_or_path).resolve()
    for spec in ROBOTS.values():
        if (MODELS_DIR / spec.file).resolve() == resolved:
            return spec.root, spec.joints
    if m.nu == 0:
        raise ValueError(f"name_or_path: {str(name_or_path)!r} has no actuators, so its robot joints are unknown")
    joints = tuple(m.joint(int(m.actuator_trnid[i, 0])).name for i in range(m.nu))
    root = m.body(int(m.body_parentid[m.jnt_bodyid[m.actuator_trnid[0, 0]]])).name
    return root, joints


def kinematic_chain(
    name_or_path: str | Path, dtype: torch.dtype = torch.float64, device: str | torch.device = "cpu", end: str = "flange"
):
    """A ``pytorch_kinematics.SerialChain`` from the robot's root body to the site ``end``.

    Parameters
    ----------
    name_or_path : str or Path
        "lwr4", "panda", "panda_elbow" or an MJCF file, as :class:`~pcmp_torch.sim.MujocoPlant` accepts.
        For a file that is not one of the installed models, the robot joints are its actuated joints (in
        actuator order) and the root is the parent body of the first one.
    dtype, device
        Of the chain's tensors.
    end : str
        Name of the end site.

    Notes
    -----
    Built from the same MJCF as the plant; joint order equals the model's robot joints.
    """
    import pytorch_kinematics as pk
    import pytorch_kinematics.mjcf as pk_mjcf
    from pytorch_kinematics import frame
    from pytorch_kinematics import transforms as tf

    if not isinstance(name_or_path, str | Path):
        raise TypeError(f"name_or_path: expected a model name or an MJCF path, got {type(name_or_path).__name__}")
    _patch_pk_joint_map()
    m = load_model(name_or_path)
    root_name, joints = _chain_spec(name_or_path, m)
    if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, end) < 0:
        raise ValueError(f"end: the model has no site {end!r}")
    root = m.body(root_name)
    root_frame = frame.Frame(
        root.name, link=frame.Link(root.name, offset=tf.Transform3d(rot=root.quat, pos=root.pos)), joint=frame.Joint()
    )
    pk_mjcf._build_chain_recurse(m, root_frame, root)
    chain = pk.SerialChain(pk.Chain(root_frame), end, root.name)
    names = tuple(chain.get_joint_parameter_names())
    if names != joints:
        raise RuntimeError(f"chain joints {names} differ from the model's robot joints {joints}")
    return chain.to(dtype=dtype, device=device)


def elbow_arc_ik(
    chain,
    elbow: torch.Tensor,
    radius: float,
    angles: torch.Tensor,
    q0: torch.Tensor,
    iters: int = 50,
    damping: float = 1e-3,
    nullspace_gain: float = 0.1,
) -> torch.Tensor:
    """Joint paths that put the flange on the elbow arc ``elbow + radius (-cos a, 0, sin a)``.

    Damped least-squares position IK (pytorch-kinematics FK/Jacobian), warm-started along the arc from
    ``q0``, with a null-space pull towards ``q0``. Returns ``[len(angles), n_joints]``.
    """
    targets = elbow + radius * torch.stack([-torch.cos(angles), torch.zeros_like(angles), torch.sin(angles)], -1)
    q = q0.clone()
    out = []
    eye = torch.eye(3, dtype=q.dtype)
    for target in targets:
        for _ in range(iters):
            pos = chain.forward_kinematics(q).get_matrix()[0, :3, 3]
            err = target - pos
            if float(err.norm()) < 1e-10:
                break
            J = chain.jacobian(q)[0, :3]
            Jp = J.T @ torch.linalg.solve(J @ J.T + damping * eye, eye)
            null = torch.eye(len(q), dtype=q.dtype) - Jp @ J
            q = q + Jp @ err + nullspace_gain * null @ (q0 - q)
        out.append(q.clone())
    return torch.stack(out)


def elbow_geometry(model: mujoco.MjModel) -> tuple[torch.Tensor, float]:
    """Elbow centre (world) and forearm length (elbow to wrist site) of a panda_elbow model."""
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    elbow = torch.as_tensor(d.body("forearm").xpos.copy())
    radius = float(math.dist(d.site("wrist").xpos, d.body("forearm").xpos))
    return elbow, radius

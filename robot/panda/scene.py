"""The MuJoCo scene of a Panda task: the arm from the same URDF, the cup, the box and obstacles.

Built with ``mujoco.MjSpec`` from the URDF used by pinocchio (``package://``
mesh paths rewritten to absolute paths), so joint ``i`` of MuJoCo is joint
``i`` of :func:`robot.panda.load_panda`:

* the finger joints are removed (the fingers stay rigidly open at
  :data:`robot.panda.model.FINGER_OPENING`);
* the 7 arm joints get position actuators (``ctrl`` = target angle, gains
  from MuJoCo Menagerie's Panda) and every robot body has ``gravcomp = 1``;
* the cup is a cylinder geom on its own body ``"cup"``, rigidly attached to
  the hand; the box walls and the obstacles are box geoms of the world;
* robot–robot contacts are excluded for parent/child bodies (MuJoCo's
  default) and for the SRDF's ``disable_collisions`` pairs; every other
  contact (robot or cup against an obstacle, non-adjacent links) is reported
  by :func:`contacts`.

Rendering is offscreen; set ``MUJOCO_GL=egl`` before MuJoCo is first
imported (this module does it with ``os.environ.setdefault``).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402  (MUJOCO_GL must be set first)
import numpy as np  # noqa: E402

from models.errors import InvalidInputError  # noqa: E402

from .collision import CUP, srdf_disabled_pairs  # noqa: E402
from .model import ARM_JOINTS, FINGER_OPENING, HAND_FRAME, PandaModel  # noqa: E402

if TYPE_CHECKING:
    from robot.panda.task import PandaTask

__all__ = [
    "KP",
    "KV",
    "build_scene",
    "contacts",
    "render_configurations",
    "set_configuration",
]

#: Position gains (N·m/rad) of the 7 arm actuators (MuJoCo Menagerie's Panda).
KP: tuple[float, ...] = (4500.0, 4500.0, 3500.0, 3500.0, 2000.0, 2000.0, 2000.0)
#: Velocity gains (N·m·s/rad) of the 7 arm actuators.
KV: tuple[float, ...] = (225.0, 225.0, 175.0, 175.0, 100.0, 100.0, 100.0)

_ROBOT_RGBA = (0.92, 0.92, 0.95, 1.0)
_CUP_RGBA = (0.85, 0.25, 0.2, 1.0)
_BOX_RGBA = (0.55, 0.4, 0.25, 0.55)
_OBSTACLE_RGBA = (0.45, 0.45, 0.5, 1.0)
_TABLE_RGBA = (0.3, 0.3, 0.32, 1.0)


def _quat_from_matrix(R: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R, dtype=float).reshape(9))
    return quat


def _yaw_quat(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def build_scene(panda: PandaModel, task: PandaTask, timestep: float = 0.002) -> mujoco.MjModel:
    """Compile the MuJoCo model of ``task``.

    Args:
        panda: the loaded Panda (gives the URDF, SRDF and mesh folder).
        task: the task (cup, box, obstacles).
        timestep: physics step (s); the control period ``task.dt`` must be a
            multiple of it for the rollouts.

    Returns:
        The compiled ``MjModel``: ``nq = nv = nu = 7``; geoms are named after
        their link (``"panda_link5"``; finger boxes ``"panda_leftfinger_0"``...),
        :data:`robot.panda.collision.CUP` and the obstacle names of
        ``task.all_obstacles()``.
    """
    urdf = panda.urdf_path.read_text(encoding="utf-8").replace("package://", f"{panda.package_dir}/")
    spec = mujoco.MjSpec.from_string(urdf)
    spec.compiler.fusestatic = False  # keep the hand (and the cup body) as separate bodies
    spec.compiler.discardvisual = False  # the URDF visuals were dropped at parse time; keep our textures
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.modelname = task.name

    # Fingers: remove their joints (and the URDF mimic's equality), leave the bodies open at FINGER_OPENING.
    for equality in list(spec.equalities):
        spec.delete(equality)
    for name in ("panda_finger_joint1", "panda_finger_joint2"):
        joint = spec.joint(name)
        body = joint.parent
        body.pos = np.asarray(body.pos) + FINGER_OPENING * np.asarray(joint.axis)
        spec.delete(joint)

    robot_bodies = [b for b in spec.bodies if b.name.startswith("panda_")]
    for body in robot_bodies:
        body.gravcomp = 1.0
        geoms = list(body.geoms)
        for k, geom in enumerate(geoms):
            geom.name = body.name if len(geoms) == 1 else f"{body.name}_{k}"
            geom.rgba = _ROBOT_RGBA

    for j, name in enumerate(ARM_JOINTS):
        joint = spec.joint(name)
        joint.armature = 0.1
        act = spec.add_actuator()
        act.name = name
        act.target = name
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=KP[j], kv=KV[j])
        act.ctrlrange = [panda.lower[j], panda.upper[j]]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-87.0 if j < 4 else -12.0, 87.0 if j < 4 else 12.0]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE

    cup = task.cup
    hand = spec.body(HAND_FRAME)
    cup_body = hand.add_body(name=CUP, pos=cup.offset.tolist(), quat=_quat_from_matrix(cup.rotation).tolist())
    cup_body.gravcomp = 1.0
    cup_body.add_geom(
        name=CUP,
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[cup.radius, cup.height / 2, 0.0],
        rgba=_CUP_RGBA,
        mass=0.1,
    )

    walls = {w.name for w in task.box.walls()}
    for obstacle in task.all_obstacles():
        rgba = _BOX_RGBA if obstacle.name in walls else _TABLE_RGBA if obstacle.name == "table" else _OBSTACLE_RGBA
        spec.worldbody.add_geom(
            name=obstacle.name,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=(obstacle.size / 2).tolist(),
            pos=obstacle.position.tolist(),
            quat=_yaw_quat(obstacle.yaw),
            rgba=rgba,
        )

    names = {b.name for b in robot_bodies}
    for pair in sorted(srdf_disabled_pairs(str(panda.srdf_path)), key=sorted):
        a, b = sorted(pair)
        if a in names and b in names:
            spec.add_exclude(bodyname1=a, bodyname2=b)
    for name in ("panda_leftfinger", "panda_rightfinger", "panda_link7", "panda_link8"):
        spec.add_exclude(bodyname1=CUP, bodyname2=name)

    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[1.0, 1.0, 1.0],
        rgb2=[0.75, 0.8, 0.88],
        width=256,
        height=256,
    )
    spec.worldbody.add_light(pos=[0.5, -0.5, 2.0], dir=[0.0, 0.2, -1.0], diffuse=[0.8, 0.8, 0.8])
    spec.worldbody.add_light(pos=[-0.5, 0.8, 1.5], dir=[0.3, -0.4, -1.0], diffuse=[0.4, 0.4, 0.4])
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    model = spec.compile()
    if model.nq != len(ARM_JOINTS) or model.nu != len(ARM_JOINTS):
        raise InvalidInputError(f"build_scene: expected 7 joints and actuators, got nq={model.nq}, nu={model.nu}")
    return model


def set_configuration(model: mujoco.MjModel, data: mujoco.MjData, q: np.ndarray) -> None:
    """Put the arm at ``q`` at rest (``qvel = 0``, ``ctrl = q``) and update kinematics and contacts."""
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.shape != (model.nq,) or not np.all(np.isfinite(q)):
        raise InvalidInputError(f"set_configuration: q must be {model.nq} finite numbers, got {q.tolist()}")
    data.qpos[:] = q
    data.qvel[:] = 0.0
    data.ctrl[:] = q
    mujoco.mj_forward(model, data)


def contacts(model: mujoco.MjModel, data: mujoco.MjData) -> list[tuple[str, str]]:
    """Active contacts of ``data`` (after ``mj_forward`` / ``mj_step``) as geom-name pairs.

    Robot–robot contacts between adjacent links never appear: MuJoCo filters
    parent/child bodies and :func:`build_scene` excludes the SRDF's disabled
    pairs. Only penetrating contacts (``dist < 0``) are returned.

    Returns:
        ``[(geom1, geom2), ...]`` in MuJoCo's order, e.g. ``("panda_link5", "box_top")``.
    """
    out = []
    for i in range(data.ncon):
        c = data.contact[i]
        if c.dist < 0:
            out.append((model.geom(c.geom1).name, model.geom(c.geom2).name))
    return out


def _tile(images: list[np.ndarray], columns: int) -> np.ndarray:
    rows = math.ceil(len(images) / columns)
    h, w, ch = images[0].shape
    canvas = np.full((rows * h, columns * w, ch), 255, dtype=np.uint8)
    for k, img in enumerate(images):
        r, c = divmod(k, columns)
        canvas[r * h:(r + 1) * h, c * w:(c + 1) * w] = img
    return canvas


def render_configurations(
    model: mujoco.MjModel,
    qs: Sequence[np.ndarray] | np.ndarray,
    path: str | Path,
    *,
    mode: str = "grid",
    width: int = 480,
    height: int = 360,
    columns: int = 4,
    lookat: Sequence[float] = (0.4, -0.1, 0.4),
    distance: float = 1.6,
    azimuth: float = 125.0,
    elevation: float = -20.0,
) -> Path:
    """Render several configurations offscreen to one PNG (like the paper's Fig. 6).

    Args:
        model: a scene from :func:`build_scene`.
        qs: ``(n, 7)`` configurations.
        path: output PNG file (parent folders are created).
        mode: ``"grid"`` (one panel per configuration, ``columns`` per row) or
            ``"overlay"`` (the average of all renders: the static scene stays
            sharp and the arm appears as ghosts).
        width, height: size of one panel (pixels).
        columns: panels per row in ``"grid"`` mode.
        lookat, distance, azimuth, elevation: the free camera.

    Returns:
        The written path.

    Raises:
        InvalidInputError: empty ``qs`` or unknown ``mode``.
        RuntimeError: no OpenGL context (e.g. EGL unavailable).
    """
    import matplotlib.image

    qs = np.atleast_2d(np.asarray(qs, dtype=float))
    if qs.shape[0] == 0 or qs.shape[1] != model.nq:
        raise InvalidInputError(f"render_configurations: qs must be (n, {model.nq}) with n >= 1, got {qs.shape}")
    if mode not in ("grid", "overlay"):
        raise InvalidInputError(f"render_configurations: mode must be 'grid' or 'overlay', got {mode!r}")
    data = mujoco.MjData(model)
    camera = mujoco.MjvCamera()
    camera.lookat[:] = lookat
    camera.distance = distance
    camera.azimuth = azimuth
    camera.elevation = elevation
    images = []
    with mujoco.Renderer(model, height=height, width=width) as renderer:
        for q in qs:
            set_configuration(model, data, q)
            renderer.update_scene(data, camera=camera)
            images.append(renderer.render().copy())
    if mode == "grid":
        canvas = _tile(images, max(1, min(columns, len(images))))
    else:
        canvas = np.mean(np.stack(images).astype(float), axis=0).round().astype(np.uint8)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    matplotlib.image.imsave(path, canvas)
    return path

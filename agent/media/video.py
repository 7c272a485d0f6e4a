"""Offscreen pixels and MP4 files: the GL backend, the G1 render model, the renderer, MP4 in/out.

Backend. `MUJOCO_GL` is respected when set (egl, osmesa, glfw). Unset, EGL and then OSMesa are
probed, each in a child process: a failed EGL attempt in this process would pin PyOpenGL to EGL
and rule OSMesa out. The winner is exported as MUJOCO_GL / PYOPENGL_PLATFORM before any GL
context exists. `mujoco.Renderer` fixes its backend when mujoco is imported, which g1talk does
long before it renders, so `OffscreenRenderer` drives `MjrContext` with the chosen context itself.
No backend: `RenderBackendError` (a UserError) naming the apt packages to install.

Look and speed, chosen by measurement on a 2-core CPU machine (Mesa llvmpipe, 640x480, CPU time
per frame, which other jobs on the machine do not skew the way wall time is skewed):
- MuJoCo's offscreen buffer defaults to 4x multisampling; on llvmpipe that alone costs 150-300 ms
  a frame. Without it: 78 ms with the full meshes. Multisampling is off (`Look.samples`).
- The robot's 393k visual triangles simplified to 101k (quadric vertex clustering in 4 mm cells,
  about one pixel at this size; smooth normals): 45 ms. 6 mm cells (66k) save 6 ms more but
  look blotchy. The floor costs about 10 ms of it, the sky 5, the robot 22.
- Shadows add about 150 ms and reflections about 20, so both are off by default
  (`Look(shadows=True)` brings shadows back). H.264 encoding adds about 5 ms, on its own thread.
The ghost is a second, coarser robot (10 mm cells) attached with MjSpec into the same model,
drawn translucent, in its own geom group so that leaving it out costs nothing; each frame its
parts that sit within 1 cm of the robot's are skipped, so only the tracking error shows.
"""

from __future__ import annotations

import copy
import functools
import importlib
import os
import queue
import subprocess
import sys
import threading
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import mujoco
import numpy as np

from control.errors import UserError
from control.robot import PELVIS_BODY, RobotConfig, build_spec, load_model

BACKENDS = ("egl", "osmesa")  # tried in this order when MUJOCO_GL is unset
APT_PACKAGES = {"egl": "libegl1 libegl-mesa0 libgl1-mesa-dri", "osmesa": "libosmesa6"}
_OFF = ("disable", "disabled", "off", "false", "0")
_AUTO = ("", "enable", "enabled", "on", "true", "1")

ROBOT_GROUP = 2  # the menagerie's visual meshes
GHOST_GROUP = 4  # the reference ghost's meshes
GHOST_PREFIX = "ghost_"
GHOST_RGBA = (0.35, 0.72, 1.0, 0.38)
GHOST_SHRINK = 0.97
GHOST_TOLERANCE_M = 0.01  # ghost parts closer than this to the robot's are left out
_LINK_SCALE_M = 0.2  # turns a part's rotation error (rad) into metres at its far end
ROBOT_NQ = 36


class RenderBackendError(UserError):
    """No offscreen OpenGL backend could be started."""


class VideoError(UserError):
    """An output file that cannot be written or a video file that cannot be read."""


# ----------------------------------------------------------------------------- backend

_selected: str | None = None

_PROBE = """
import mujoco
from mujoco.{name} import GLContext
ctx = GLContext(16, 16)
ctx.make_current()
model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
con.free()
ctx.free()
"""


def _install_hint(names: tuple[str, ...] = BACKENDS) -> str:
    parts = [
        f"apt-get install -y {APT_PACKAGES[n]} ({'EGL' if n == 'egl' else 'OSMesa'})"
        for n in names
        if n in APT_PACKAGES
    ]
    if parts:
        return "install one: " + " or ".join(parts)
    return "it needs a display; unset MUJOCO_GL to render headless with EGL or OSMesa"


def _probe(name: str) -> str | None:
    """None when backend `name` can create a MuJoCo GL context, else why not (one line)."""
    env = dict(os.environ, MUJOCO_GL=name)
    if name in APT_PACKAGES:
        env["PYOPENGL_PLATFORM"] = name
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE.format(name=name)],
            env=env,
            capture_output=True,
            check=False,
            text=True,
            timeout=60,
        )
    except subprocess.TimeoutExpired:
        return "timed out creating a context"
    if proc.returncode == 0:
        return None
    lines = [ln.strip() for ln in proc.stderr.strip().splitlines() if ln.strip()]
    return lines[-1][:160] if lines else f"exit code {proc.returncode}"


def select_backend() -> str:
    """The GL backend to render with (egl, osmesa or glfw), chosen once per process."""
    global _selected
    if _selected is not None:
        return _selected
    requested = os.environ.get("MUJOCO_GL", "").strip().lower()
    if requested in _OFF:
        raise RenderBackendError(
            f"MUJOCO_GL={requested} turns rendering off; unset it or set "
            "MUJOCO_GL=egl or MUJOCO_GL=osmesa"
        )
    if requested not in _AUTO:
        # An explicit choice is respected; it is checked when the first context is created.
        _selected = requested
        return _selected
    platform = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower()
    if "OpenGL" in sys.modules and platform in BACKENDS:
        candidates: tuple[str, ...] = (platform,)  # PyOpenGL is already bound to this one
    else:
        candidates = BACKENDS
    reasons = []
    for name in candidates:
        why = _probe(name)
        if why is None:
            os.environ["MUJOCO_GL"] = name
            os.environ["PYOPENGL_PLATFORM"] = name
            _selected = name
            return name
        reasons.append(f"{name}: {why}")
    raise RenderBackendError(
        f"no offscreen OpenGL backend works ({'; '.join(reasons)}); {_install_hint(candidates)}"
    )


def _context_class(name: str):
    if name in APT_PACKAGES:
        os.environ.setdefault("PYOPENGL_PLATFORM", name)
    module = "glfw" if name == "glx" else name  # mujoco serves MUJOCO_GL=glx through GLFW
    try:
        return importlib.import_module(f"mujoco.{module}").GLContext
    except (ImportError, AttributeError, OSError, RuntimeError) as exc:
        raise RenderBackendError(
            f"MUJOCO_GL={name} cannot be used ({str(exc).splitlines()[0]}); "
            f"{_install_hint((name,))}"
        ) from None


# ----------------------------------------------------------------------------- the look


@dataclass(frozen=True)
class Look:
    """How frames look; the defaults are the measured fast look (module docstring)."""

    shadows: bool = False
    reflections: bool = False
    samples: int = 0  # multisampling of the offscreen buffer (llvmpipe: very expensive)
    robot_cell_m: float = 0.004  # mesh simplification cell of the robot (0: full meshes)
    ghost_cell_m: float = 0.010  # and of the translucent ghost


def simplify_mesh(
    verts: np.ndarray, faces: np.ndarray, cell: float
) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering on a `cell`-metre grid, each cluster placed at its quadric optimum.

    The point that minimizes the squared distances to the planes of the faces around a cluster
    keeps edges and corners where the plain cluster mean would round them off; it is clipped to
    the cluster's own bounding box so that a flat or ill-conditioned cluster cannot spike out.
    """
    v = np.asarray(verts, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    cells = np.floor((v - v.min(axis=0)) / cell).astype(np.int64)
    keys = (cells[:, 0] << 42) | (cells[:, 1] << 21) | cells[:, 2]  # one int: a fast 1-D unique
    _, cluster = np.unique(keys, return_inverse=True)
    k = int(cluster.max()) + 1

    def total(idx: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Per-cluster sums (k, ...) of rows (n, ...); bincount is far faster than add.at."""
        flat = values.reshape(len(values), -1)
        out = np.stack(
            [np.bincount(idx, weights=flat[:, c], minlength=k) for c in range(flat.shape[1])],
            axis=1,
        )
        return out.reshape((k, *values.shape[1:]))

    counts = np.bincount(cluster, minlength=k)
    mean = total(cluster, v) / counts[:, None]
    order = np.argsort(cluster, kind="stable")
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    lo = np.minimum.reduceat(v[order], starts, axis=0)
    hi = np.maximum.reduceat(v[order], starts, axis=0)
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(n, axis=1)
    unit = n / np.maximum(area, 1e-15)[:, None]
    offset = -np.einsum("ij,ij->i", unit, tri[:, 0])
    quad_a = area[:, None, None] * unit[:, :, None] * unit[:, None, :]
    quad_b = -(area * offset)[:, None] * unit
    corners = cluster[f]
    idx = corners.T.ravel()
    big_a = total(idx, np.concatenate([quad_a] * 3))
    big_b = total(idx, np.concatenate([quad_b] * 3))
    # A small pull towards the mean makes flat and edge clusters solvable.
    lam = 1e-3 * np.trace(big_a, axis1=1, axis2=2) / 3.0 + 1e-12
    big_a += lam[:, None, None] * np.eye(3)
    big_b += lam[:, None] * mean
    pos = np.clip(np.linalg.solve(big_a, big_b[:, :, None])[:, :, 0], lo, hi)
    nf = corners
    keep = (nf[:, 0] != nf[:, 1]) & (nf[:, 1] != nf[:, 2]) & (nf[:, 0] != nf[:, 2])
    nf = nf[keep]
    s = np.sort(nf, axis=1)
    _, first = np.unique((s[:, 0] << 42) | (s[:, 1] << 21) | s[:, 2], return_index=True)
    nf = nf[np.sort(first)]
    used = np.unique(nf)
    remap = np.full(k, -1, dtype=np.int64)
    remap[used] = np.arange(used.size)
    return pos[used], remap[nf]


# ----------------------------------------------------------------------------- the render model


@dataclass(frozen=True)
class RenderModel:
    """The G1 (visual meshes only) plus a translucent ghost copy, on the scene's floor."""

    model: mujoco.MjModel
    ghost_qpos_adr: int  # the ghost's 36 qpos values start here
    triangles: int  # robot triangles drawn per frame (without the ghost)
    robot_geoms: np.ndarray  # visual geom ids of the robot ...
    ghost_geoms: np.ndarray  # ... and of the same parts of the ghost, in the same order


def _visual_spec(
    robot: RobotConfig, base: mujoco.MjModel, cell: float, prefix: str, ghost: bool
) -> mujoco.MjSpec:
    """The robot's spec with only its visual geoms, their meshes simplified to `cell`."""
    spec = build_spec(robot)
    geoms = list(spec.geoms)
    if len(geoms) != base.ngeom:
        raise RuntimeError("robot spec and compiled model disagree on geoms")
    for act in list(spec.actuators):
        spec.delete(act)
    for exclude in list(spec.excludes):
        spec.delete(exclude)
    for key in list(spec.keys):  # their ctrl would refer to the deleted actuators
        spec.delete(key)
    for gid, geom in enumerate(geoms):
        if base.geom_bodyid[gid] == 0:
            continue  # the floor and other world geoms stay as they are
        if geom.type != mujoco.mjtGeom.mjGEOM_MESH or base.geom_group[gid] != ROBOT_GROUP:
            spec.delete(geom)
            continue
        mesh_id = base.geom_dataid[gid]
        v0, nv = base.mesh_vertadr[mesh_id], base.mesh_vertnum[mesh_id]
        f0, nf = base.mesh_faceadr[mesh_id], base.mesh_facenum[mesh_id]
        verts, faces = base.mesh_vert[v0 : v0 + nv], base.mesh_face[f0 : f0 + nf]
        if cell > 0:
            small_v, small_f = simplify_mesh(verts, faces, cell)
            if len(small_f) >= 64:  # tiny parts collapse: keep them as they are
                verts, faces = small_v, small_f
        mesh = spec.add_mesh()
        mesh.name = f"{prefix}lod_{gid}"
        mesh.uservert = np.asarray(verts, dtype=np.float64).ravel().tolist()
        mesh.userface = np.asarray(faces, dtype=np.int64).ravel().tolist()
        mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
        mesh.maxhullvert = 4  # hulls serve collisions only: keep the compiler's work small
        mesh.smoothnormal = True  # clustered meshes shade blotchy with crease-split normals
        if ghost:
            # A slightly shrunken ghost hides inside the robot where the two agree, so only the
            # tracking error shows (and coincident surfaces do not z-fight).
            mesh.scale = np.full(3, GHOST_SHRINK)
        geom.meshname = mesh.name
        # The compiled vertices are already in the geom's mesh frame: place them with the
        # compiled geom frame; the compiler composes any re-centring into the geom again.
        geom.pos = base.geom_pos[gid].copy()
        geom.quat = base.geom_quat[gid].copy()
        if ghost:
            geom.material = ""
            geom.rgba = np.array(GHOST_RGBA)
            geom.group = GHOST_GROUP
    for mesh in list(spec.meshes):
        if not mesh.name.startswith(f"{prefix}lod_"):
            spec.delete(mesh)
    return spec


def _style_scene(spec: mujoco.MjSpec) -> None:
    """A lighter floor and sky than the menagerie's night blue: robot and captions read better."""
    for tex in spec.textures:
        if tex.type == mujoco.mjtTexture.mjTEXTURE_SKYBOX:
            tex.rgb1 = np.array([0.62, 0.72, 0.82])
            tex.rgb2 = np.array([0.30, 0.36, 0.44])
        elif tex.name == "groundplane":
            tex.rgb1 = np.array([0.36, 0.40, 0.45])
            tex.rgb2 = np.array([0.30, 0.34, 0.39])
            tex.markrgb = np.array([0.55, 0.58, 0.62])
    spec.visual.rgba.haze = np.array([0.55, 0.62, 0.70, 1.0])
    spec.visual.headlight.ambient = np.array([0.25, 0.25, 0.25])
    spec.visual.headlight.diffuse = np.array([0.55, 0.55, 0.55])


@functools.lru_cache(maxsize=4)
def render_model(
    robot: RobotConfig = RobotConfig(), robot_cell_m: float = 0.004, ghost_cell_m: float = 0.010
) -> RenderModel:
    """Build (once per configuration) the render model; copy it before changing it."""
    base = load_model(robot)
    spec = _visual_spec(robot, base, robot_cell_m, "", ghost=False)
    ghost = _visual_spec(robot, base, ghost_cell_m, GHOST_PREFIX, ghost=True)
    spec.worldbody.add_frame().attach_body(ghost.body(PELVIS_BODY), GHOST_PREFIX, "")
    _style_scene(spec)
    model = spec.compile()
    joint = mujoco.mj_name2id(
        model,
        mujoco.mjtObj.mjOBJ_JOINT,
        GHOST_PREFIX + mujoco.mj_id2name(base, mujoco.mjtObj.mjOBJ_JOINT, 0),
    )
    if model.nq != 2 * ROBOT_NQ or joint < 0:
        raise RuntimeError(f"render model has nq={model.nq}; expected two G1s")
    tris = sum(
        int(model.mesh_facenum[model.geom_dataid[g]])
        for g in range(model.ngeom)
        if model.geom_group[g] == ROBOT_GROUP and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
    )
    robot_geoms = np.flatnonzero(model.geom_group == ROBOT_GROUP)
    ghost_geoms = np.flatnonzero(model.geom_group == GHOST_GROUP)
    names = [
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g])
        for g in robot_geoms
    ]
    ghost_names = [
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g])
        for g in ghost_geoms
    ]
    if [GHOST_PREFIX + n for n in names] != ghost_names:
        raise RuntimeError("robot and ghost parts do not pair up in the render model")
    return RenderModel(
        model=model,
        ghost_qpos_adr=int(model.jnt_qposadr[joint]),
        triangles=tris,
        robot_geoms=robot_geoms,
        ghost_geoms=ghost_geoms,
    )


# ----------------------------------------------------------------------------- cameras


@dataclass(frozen=True)
class CameraPose:
    """A free MuJoCo camera: looks at `lookat` from `distance` m, angles in degrees."""

    lookat: tuple[float, float, float]
    distance: float
    azimuth: float
    elevation: float

    def mjv(self) -> mujoco.MjvCamera:
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = self.lookat
        cam.distance = self.distance
        cam.azimuth = self.azimuth
        cam.elevation = self.elevation
        return cam


# ----------------------------------------------------------------------------- the renderer


class OffscreenRenderer:
    """Renders the robot (and optionally the ghost) at given qpos into RGB arrays."""

    def __init__(
        self, width: int, height: int, look: Look = Look(), robot: RobotConfig = RobotConfig()
    ):
        self.backend = select_backend()
        context_cls = _context_class(self.backend)
        rm = render_model(robot, look.robot_cell_m, look.ghost_cell_m)
        self.render_model = rm
        self.model = copy.copy(rm.model)
        self.model.vis.global_.offwidth = max(int(width), int(self.model.vis.global_.offwidth))
        self.model.vis.global_.offheight = max(int(height), int(self.model.vis.global_.offheight))
        self.model.vis.quality.offsamples = int(look.samples)
        self.width, self.height = int(width), int(height)
        self._ctx = None
        self._con = None
        try:
            self._ctx = context_cls(
                self.model.vis.global_.offwidth, self.model.vis.global_.offheight
            )
            self._ctx.make_current()
            self._con = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_100)
        except Exception as exc:  # EGL/OSMesa raise ImportError, RuntimeError or ctypes errors
            self.close()
            raise RenderBackendError(
                f"cannot start {self.backend} rendering ({str(exc).splitlines()[0][:160]}); "
                f"{_install_hint((self.backend,))}"
            ) from None
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self.scene = mujoco.MjvScene(self.model, maxgeom=1000)
        flags = self.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = look.shadows
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = look.reflections
        self.option = mujoco.MjvOption()
        self.option.geomgroup[:] = 0
        self.option.geomgroup[0] = 1  # the floor
        self.option.geomgroup[ROBOT_GROUP] = 1
        self.data = mujoco.MjData(self.model)
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._pixels = np.empty((self.height, self.width, 3), dtype=np.uint8)
        self._pert = mujoco.MjvPerturb()

    def render(
        self, qpos: np.ndarray, camera: CameraPose, ghost_qpos: np.ndarray | None = None
    ) -> np.ndarray:
        """(height, width, 3) uint8 RGB of the robot at qpos (36,), the ghost at ghost_qpos."""
        if self._con is None:
            raise RuntimeError("renderer is closed")
        self._ctx.make_current()
        d = self.data
        d.qpos[:ROBOT_NQ] = qpos
        g = self.render_model.ghost_qpos_adr
        if ghost_qpos is not None:
            d.qpos[g : g + ROBOT_NQ] = ghost_qpos
        else:
            d.qpos[g : g + ROBOT_NQ] = qpos
        self.option.geomgroup[GHOST_GROUP] = ghost_qpos is not None
        mujoco.mj_kinematics(self.model, d)
        if ghost_qpos is not None:
            self._hide_matching_ghost_parts()
        mujoco.mj_comPos(self.model, d)
        mujoco.mj_camlight(self.model, d)  # the scene's light is placed here, not in kinematics
        mujoco.mjv_updateScene(
            self.model,
            d,
            self.option,
            self._pert,
            camera.mjv(),
            mujoco.mjtCatBit.mjCAT_ALL,
            self.scene,
        )
        mujoco.mjr_render(self._rect, self.scene, self._con)
        mujoco.mjr_readPixels(self._pixels, None, self._rect, self._con)
        return self._pixels[::-1].copy()  # OpenGL rows start at the bottom

    def _hide_matching_ghost_parts(self) -> None:
        """Alpha 0 (which the scene skips) on ghost parts that sit where the robot's parts are."""
        rm, d, m = self.render_model, self.data, self.model
        # Body frames, not geom frames: the two copies' meshes are simplified differently, so
        # their geom frames (at each mesh's own centre) differ even in the same pose.
        rb, gb = m.geom_bodyid[rm.robot_geoms], m.geom_bodyid[rm.ghost_geoms]
        dpos = np.linalg.norm(d.xpos[gb] - d.xpos[rb], axis=1)
        ra = d.xmat[rb].reshape(-1, 3, 3)
        ga = d.xmat[gb].reshape(-1, 3, 3)
        cos = (np.einsum("nij,nij->n", ra, ga) - 1.0) / 2.0
        angle = np.arccos(np.clip(cos, -1.0, 1.0))
        hidden = dpos + _LINK_SCALE_M * angle < GHOST_TOLERANCE_M
        self.model.geom_rgba[rm.ghost_geoms, 3] = np.where(hidden, 0.0, GHOST_RGBA[3])

    def close(self) -> None:
        """Free the GL resources now (OSMesa must not be freed during interpreter shutdown)."""
        if self._con is not None:
            if self._ctx is not None:
                self._ctx.make_current()
            self._con.free()
            self._con = None
        if self._ctx is not None:
            self._ctx.free()
            self._ctx = None

    def __enter__(self) -> OffscreenRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ----------------------------------------------------------------------------- MP4 out


def _video_codec() -> str:
    import av

    return "libx264" if "libx264" in av.codecs_available else "mpeg4"


class Mp4Writer:
    """H.264 video plus AAC mono audio, muxed in time order with PyAV (ffmpeg inside its wheel).

    Frame k is shown from k/fps; audio sample n plays at n/sample_rate: both start at zero, so
    a pose and the sound at the same time line up. The audio is padded or cut to the video.
    """

    AUDIO_CHUNK = 1024  # the AAC frame size

    def __init__(
        self,
        path: str | Path,
        width: int,
        height: int,
        fps: float,
        audio: np.ndarray | None = None,
        sample_rate: int = 22050,
        crf: int = 23,
        preset: str = "veryfast",
        threaded: bool = True,
    ):
        import av

        self.path = Path(path)
        self.fps = Fraction(fps).limit_denominator(1001)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            # faststart: the index goes first, so browsers play the file while it loads.
            self._out = av.open(
                str(self.path), mode="w", format="mp4", options={"movflags": "faststart"}
            )
        except (OSError, av.FFmpegError) as exc:
            raise VideoError(f"cannot write {self.path}: {exc}") from None
        codec = _video_codec()
        self._video = self._out.add_stream(codec, rate=self.fps)
        self._video.width, self._video.height = int(width), int(height)
        self._video.pix_fmt = "yuv420p"
        if codec == "libx264":
            self._video.options = {"crf": str(crf), "preset": preset}
        self._audio = None
        self._samples = None
        self._sent = 0
        if audio is not None:
            self.sample_rate = int(sample_rate)
            self._audio = self._out.add_stream("aac", rate=self.sample_rate)
            self._audio.layout = "mono"
            self._audio.bit_rate = 96000
            self._samples = np.asarray(audio, dtype=np.float32)
        self.frames = 0
        self._closed = False
        self._error: Exception | None = None
        # Encoding on a second thread overlaps the next frame's rendering (MuJoCo's GL calls
        # and PyAV's encoder both release the GIL).
        self._queue: queue.Queue | None = queue.Queue(maxsize=4) if threaded else None
        if self._queue is not None:
            self._worker = threading.Thread(target=self._drain, name="mp4-writer", daemon=True)
            self._worker.start()

    def write(self, rgb: np.ndarray) -> None:
        """Queue one RGB frame (height, width, 3) uint8; encoded on the writer's thread."""
        if self._error is not None:
            raise VideoError(f"cannot write {self.path}: {self._error}")
        if self._queue is None:
            self._encode(rgb)
        else:
            self._queue.put(rgb)

    def _drain(self) -> None:
        while (rgb := self._queue.get()) is not None:
            if self._error is None:
                try:
                    self._encode(rgb)
                except Exception as exc:  # reported by the next write() or close()
                    self._error = exc

    def _encode(self, rgb: np.ndarray) -> None:
        import av

        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        frame.pts = self.frames
        frame.time_base = 1 / self.fps
        for packet in self._video.encode(frame):
            self._out.mux(packet)
        self.frames += 1
        self._send_audio(self.frames / self.fps)

    def _send_audio(self, until_s: float, final: bool = False) -> None:
        import av

        if self._audio is None:
            return
        total = round(float(self.frames / self.fps) * self.sample_rate) if final else None
        end = total if final else int(float(until_s) * self.sample_rate)
        while self._sent < end:
            n = min(self.AUDIO_CHUNK, end - self._sent)
            if not final and n < self.AUDIO_CHUNK:
                break
            chunk = np.zeros(n, dtype=np.float32)
            src = self._samples[self._sent : self._sent + n]
            chunk[: len(src)] = src
            af = av.AudioFrame.from_ndarray(chunk[None, :], format="fltp", layout="mono")
            af.sample_rate = self.sample_rate
            af.pts = self._sent
            af.time_base = Fraction(1, self.sample_rate)
            for packet in self._audio.encode(af):
                self._out.mux(packet)
            self._sent += n

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._queue is not None:
            self._queue.put(None)
            self._worker.join()
        try:
            if self._error is not None:
                raise VideoError(f"cannot write {self.path}: {self._error}")
            for packet in self._video.encode(None):
                self._out.mux(packet)
            if self._audio is not None:
                self._send_audio(0.0, final=True)
                for packet in self._audio.encode(None):
                    self._out.mux(packet)
        finally:
            self._out.close()

    def __enter__(self) -> Mp4Writer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ----------------------------------------------------------------------------- MP4 in


@dataclass(frozen=True)
class Mp4Info:
    """What a decoded MP4 holds (for tests, the benchmark and users checking a file)."""

    width: int
    height: int
    fps: float
    frames: int  # decoded video frames
    duration_s: float  # the container's duration
    video_duration_s: float
    audio_rate: int | None
    audio_duration_s: float | None  # the audio stream's duration
    audio_samples: int | None  # decoded samples (AAC pads the last frame)


def _open(path: str | Path):
    import av

    try:
        return av.open(str(path))
    except (OSError, av.FFmpegError) as exc:
        raise VideoError(f"cannot read video {path}: {exc}") from None


def probe_mp4(path: str | Path) -> Mp4Info:
    """Decode every frame and sample of an MP4 and report what it holds."""
    with _open(path) as c:
        vs = c.streams.video[0]
        frames = sum(1 for _ in c.decode(video=0))
        width, height = vs.codec_context.width, vs.codec_context.height
        fps = float(vs.average_rate or vs.base_rate or 0)
        vdur = float(vs.duration * vs.time_base) if vs.duration else frames / max(fps, 1e-9)
        duration = float(c.duration) / 1e6 if c.duration else vdur
    rate = adur = samples = None
    with _open(path) as c:
        if c.streams.audio:
            a = c.streams.audio[0]
            rate = a.codec_context.sample_rate
            adur = float(a.duration * a.time_base) if a.duration else None
            samples = sum(f.samples for f in c.decode(audio=0))
    return Mp4Info(width, height, fps, frames, duration, vdur, rate, adur, samples)


def decode_frames(path: str | Path) -> tuple[np.ndarray, list[np.ndarray]]:
    """(presentation times s, RGB frames) of an MP4's video stream."""
    times, frames = [], []
    with _open(path) as c:
        for f in c.decode(video=0):
            times.append(float(f.pts * f.time_base))
            frames.append(f.to_ndarray(format="rgb24"))
    order = np.argsort(times)
    return np.asarray(times)[order], [frames[i] for i in order]


def decode_audio(path: str | Path) -> tuple[float, np.ndarray, int]:
    """(time of the first sample s, mono float samples, sample rate) of an MP4's audio."""
    start = None
    parts = []
    with _open(path) as c:
        if not c.streams.audio:
            raise VideoError(f"{path} has no audio stream")
        rate = c.streams.audio[0].codec_context.sample_rate
        for f in c.decode(audio=0):
            if start is None:
                start = float(f.pts * f.time_base) if f.pts is not None else 0.0
            x = f.to_ndarray()
            parts.append(x.mean(axis=0) if x.ndim == 2 else x)
    samples = np.concatenate(parts).astype(np.float32) if parts else np.zeros(0, np.float32)
    return (start or 0.0), samples, int(rate)

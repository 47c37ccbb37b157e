"""The arm, the part and the force as Foxglove's well-known messages (``foxglove.messages``).

One :class:`ArmScene` per run, built from the arm's MuJoCo model and the parts (the real one and the
one the controller is told); it turns a log row (``io.results.ARM_COLUMNS``: ``t``, ``q``, ``F``,
``F_true``, ``F_d``, ``phase``) into the messages of the 3D view:

- ``/forcetrack/tf`` (``foxglove.FrameTransforms``): every body of the arm (parent -> child, as in
  the model's tree, rooted at ``world``) and the ``tcp`` frame (child of the tool body; z into the
  part). Poses from the logged joint positions ``q`` by forward kinematics (``mj_kinematics`` on a
  data of its own), so a robot's log (which has no MuJoCo state) draws the same. Quaternions in
  Foxglove's order (x, y, z, w); translations in m.
- ``/forcetrack/scene`` (``foxglove.SceneUpdate``), written once at the start: the arm's geoms on
  their bodies' frames (``frame_locked``: they move with the transforms), the part's surface (a
  triangle mesh from its height function, in the world frame), the told surface where it differs
  (translucent; where the task has it: moved along its normal by the row's ``told_offset``, the
  scenario's ``workpiece.reference_offset`` and, with ``reference = 'estimated'``, the move to the
  approach's contact), and the pad. When ``told_offset`` changes, the told surface is written again
  (the same entity id: Foxglove replaces it).
- ``/forcetrack/force`` (``foxglove.SceneUpdate``): the contact force on the tcp frame, an arrow
  along the tool axis into the part whose length is 0.1 m per F_d (the true force where the backend
  knows it, else the measured one), beside a thin grey arrow of F_d.

Rates: the state topic carries every period; transforms and the force arrow are written at
``rate`` Hz (default :data:`SCENE_RATE`) of simulated time, which Foxglove interpolates between.
They are built on the log's writer thread (about 0.1 ms of Python a message, the GIL's for that
long; the part's mesh, ~10 ms, before the run).
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Mapping

import numpy as np

__all__ = ["ArmScene", "force_of", "TOPIC_STATE", "TOPIC_TF", "TOPIC_SCENE", "TOPIC_FORCE", "SCENE_RATE",
           "WORLD", "TCP", "ARROW_PER_FD"]

TOPIC_STATE = "/forcetrack/state"
TOPIC_TF = "/forcetrack/tf"
TOPIC_SCENE = "/forcetrack/scene"
TOPIC_FORCE = "/forcetrack/force"
#: Hz of simulated time at which transforms and the force arrow are logged
SCENE_RATE = 50.0
WORLD, TCP = "world", "tcp"
#: m of arrow per F_d of force
ARROW_PER_FD = 0.1
#: the told surface's entity id in the scene
TOLD_ID = "told surface"
#: grid of the part's surface mesh (along x, along y)
SURFACE_GRID = (61, 31)

# MuJoCo's geom types (mjtGeom)
_PLANE, _HFIELD, _SPHERE, _CAPSULE, _ELLIPSOID, _CYLINDER, _BOX, _MESH = 0, 1, 2, 3, 4, 5, 6, 7


def _messages() -> Any:
    import foxglove.messages as fm

    return fm


def _quat_xyzw(wxyz: Any) -> tuple[float, float, float, float]:
    return float(wxyz[1]), float(wxyz[2]), float(wxyz[3]), float(wxyz[0])


def _stamp(t: float) -> Any:
    fm = _messages()
    ns = max(int(round(t * 1e9)), 0)
    return fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


class ArmScene:
    """Foxglove messages of one arm run (see the module docstring).

    ``model``: the arm's ``mujoco.MjModel`` (its part geom, if any, is drawn from ``part`` instead);
    ``qpos_adr``: the arm joints' qpos addresses (the order of the log's ``q``); ``tcp_site``,
    ``pad_geom``, ``part_geom`` (-1: none): ids in the model; ``part``: the real part
    (``plants.parts.Part``), ``told``: the surface the controller is told (drawn where it differs);
    ``told_offset``: m, how far the told surface stands off ``told`` along its outward normal (the
    task's ``offset``: ``task.polishing.PolishingTask.frame``); ``rate``: Hz of simulated time for
    transforms and the force arrow.
    """

    def __init__(self, model: Any, qpos_adr: Iterable[int], tcp_site: int, pad_geom: int, part_geom: int,
                 part: Any, told: Any = None, rate: float = SCENE_RATE, told_offset: float = 0.0) -> None:
        import mujoco

        self._mj = mujoco
        self.model = model
        self.data = mujoco.MjData(model)
        self.qpos_adr = np.asarray(list(qpos_adr), dtype=int)
        self.tcp_site, self.pad_geom, self.part_geom = int(tcp_site), int(pad_geom), int(part_geom)
        self.part, self.told = part, told
        self.told_offset = float(told_offset)
        if not math.isfinite(self.told_offset):
            raise ValueError(f"told_offset = {told_offset}: must be a finite number of m")
        if not rate > 0:
            raise ValueError(f"rate = {rate}: must be > 0 Hz")
        self.period = 1.0 / float(rate)
        self._next = -math.inf
        self._static: Any = None
        names = [model.body(i).name or f"body{i}" for i in range(model.nbody)]
        names[0] = WORLD
        self.frame_names = names
        self.parent = [int(p) for p in model.body_parentid]
        self.tcp_body = int(model.site_bodyid[self.tcp_site])
        self.tcp_pos = np.array(model.site_pos[self.tcp_site], dtype=float)
        self.tcp_quat = np.array(model.site_quat[self.tcp_site], dtype=float)

    @classmethod
    def for_backend(cls, backend: Any, task: Any, rate: float = SCENE_RATE) -> "ArmScene":
        """The scene of an in-process :class:`~forcetrack.backends.mujoco_arm.MujocoArm` (its model;
        the task's told surface)."""
        arm = backend.arm
        return cls(backend.model, arm.qpos_adr, arm.tcp_site, backend.pad_geom, backend.part_geom,
                   backend.part, task.told, rate, float(getattr(task, "offset", 0.0)))

    @classmethod
    def for_scenario(cls, sc: Any, task: Any = None, rate: float = SCENE_RATE) -> "ArmScene":
        """The scene of an arm scenario, its model built here (for a robot: the arm the scenario
        names, with its part where the scenario puts it)."""
        from ..runtime.build import make_task, mujoco_config
        from ..backends.mujoco_arm import MujocoArm

        task = task or make_task(sc)
        return cls.for_backend(MujocoArm(mujoco_config(sc, task)), task, rate)

    # -- the messages of one row --------------------------------------------------------------
    def due(self, t: float) -> bool:
        """Whether a row at time ``t`` (s) gets transforms and a force arrow (``rate``)."""
        if t >= self._next or t < self._next - 2 * self.period:  # (a clock that went back: restart)
            self._next = t + self.period - 1e-9
            return True
        return False

    def messages(self, row: Mapping[str, Any]) -> list[tuple[str, Any]]:
        """(topic, message) for one row: the static scene before the first row's transforms, then
        the transforms and the force arrow at ``rate`` (about 0.1 ms of Python a row due)."""
        t = float(np.ravel(row["t"])[0])
        first = self._next == -math.inf
        if not self.due(t):
            return []
        out: list[tuple[str, Any]] = []
        moved = self.move_told(row.get("told_offset", self.told_offset), t)
        if first:  # (the static scene draws the told surface where the row has it)
            out.append((TOPIC_SCENE, self.static_scene(t)))
        elif moved is not None:
            out.append((TOPIC_SCENE, moved))
        out.append((TOPIC_TF, self.transforms(t, row["q"])))
        out.append((TOPIC_FORCE, self.force_arrow(t, force_of(row), float(np.ravel(row.get("F_d", math.nan))[0]))))
        return out

    def transforms(self, t: float, q: Any) -> Any:
        """``foxglove.FrameTransforms`` at time t (s) for joint positions q (rad / m)."""
        fm = _messages()
        m, d = self.model, self.data
        d.qpos[self.qpos_adr] = np.asarray(q, dtype=float)
        self._mj.mj_kinematics(m, d)
        xq, xp = d.xquat.tolist(), d.xpos.tolist()
        stamp = _stamp(t)
        names = self.frame_names
        V, Q, FT = fm.Vector3, fm.Quaternion, fm.FrameTransform
        out = []
        for i in range(1, m.nbody):  # on floats: for ten bodies, numpy's calls cost more than this
            p = self.parent[i]
            (w, x, y, z), (bw, bx, by, bz) = xq[p], xq[i]
            x, y, z = -x, -y, -z  # the parent's inverse rotation
            rw, rx = w * bw - x * bx - y * by - z * bz, w * bx + x * bw + y * bz - z * by
            ry, rz = w * by - x * bz + y * bw + z * bx, w * bz + x * by - y * bx + z * bw
            dx, dy, dz = xp[i][0] - xp[p][0], xp[i][1] - xp[p][1], xp[i][2] - xp[p][2]
            cx, cy, cz = y * dz - z * dy, z * dx - x * dz, x * dy - y * dx  # the offset rotated: v + 2 (w c + u x c)
            vx = dx + 2.0 * (w * cx + y * cz - z * cy)
            vy = dy + 2.0 * (w * cy + z * cx - x * cz)
            vz = dz + 2.0 * (w * cz + x * cy - y * cx)
            out.append(FT(timestamp=stamp, parent_frame_id=names[p], child_frame_id=names[i],
                          translation=V(x=vx, y=vy, z=vz), rotation=Q(x=rx, y=ry, z=rz, w=rw)))
        tp = self.tcp_pos
        out.append(fm.FrameTransform(timestamp=stamp, parent_frame_id=names[self.tcp_body],
                                     child_frame_id=TCP, translation=fm.Vector3(x=float(tp[0]), y=float(tp[1]),
                                                                                z=float(tp[2])),
                                     rotation=_quat(self.tcp_quat)))
        return fm.FrameTransforms(transforms=out)

    def force_arrow(self, t: float, F: float, F_d: float) -> Any:
        """``foxglove.SceneUpdate`` with the force arrow (N) and the F_d arrow on the tcp frame."""
        fm = _messages()
        scale = ARROW_PER_FD / F_d if F_d > 0 else ARROW_PER_FD / 10.0
        arrows = []
        for value, diameter, color in ((F_d, 0.004, fm.Color(r=0.6, g=0.6, b=0.6, a=0.5)),
                                       (F, 0.008, fm.Color(r=0.95, g=0.35, b=0.1, a=1.0))):
            length = max(value, 0.0) * scale if value == value else 0.0
            head = min(0.2 * length, 0.02)
            # +x of the arrow along the tcp's +z (into the part), its tip at the pad face
            arrows.append(fm.ArrowPrimitive(
                pose=fm.Pose(position=fm.Vector3(x=0.0, y=0.0, z=-length),
                             orientation=fm.Quaternion(x=0.0, y=-math.sqrt(0.5), z=0.0, w=math.sqrt(0.5))),
                shaft_length=max(length - head, 0.0), shaft_diameter=diameter, head_length=head,
                head_diameter=2.5 * diameter, color=color))
        ent = fm.SceneEntity(timestamp=_stamp(t), frame_id=TCP, id="force", frame_locked=True, arrows=arrows,
                             metadata=[fm.KeyValuePair(key="F", value=f"{F:.4g} N"),
                                       fm.KeyValuePair(key="F_d", value=f"{F_d:.4g} N")])
        return fm.SceneUpdate(entities=[ent])

    def move_told(self, offset: Any, t: float) -> Any:
        """The told surface at ``offset`` (m along its normal; a log row's ``told_offset``) from
        time ``t`` (s) on: None where it does not move (the same offset, or a NaN or an infinity: not
        logged, or not a place), else
        the ``foxglove.SceneUpdate`` of the told surface moved (the same entity id, which Foxglove
        replaces; a deletion where it is back on the real part), and the static scene is rebuilt
        with it on its next call."""
        o = float(np.ravel(offset)[0])
        if not math.isfinite(o) or o == self.told_offset:
            return None
        self.told_offset = o
        self._static = None
        fm = _messages()
        stamp = _stamp(t)
        told = self._told_entity(stamp)
        if told is None:
            return fm.SceneUpdate(deletions=[fm.SceneEntityDeletion(
                timestamp=stamp, type=fm.SceneEntityDeletionType.MatchingId, id=TOLD_ID)])
        return fm.SceneUpdate(entities=[told])

    def _told_entity(self, stamp: Any) -> Any:
        """The told surface's entity, or None where it is the real part in place (drawn as the part)."""
        if self.part is None or self.told is None:
            return None
        if self.told_offset == 0.0 and _same_surface(self.part, self.told):
            return None
        return _surface_entity(self.told, TOLD_ID, _messages().Color(r=0.2, g=0.5, b=0.9, a=0.35), stamp,
                               self.told_offset)

    def static_scene(self, t: float) -> Any:
        """``foxglove.SceneUpdate``: the arm's geoms, the part, the told surface, the pad; built on
        the first call (stamped t, s; about 10 ms, the part's mesh) and the same message after."""
        if self._static is None:
            self._static = self._build_static(t)
        return self._static

    def _build_static(self, t: float) -> Any:
        fm = _messages()
        m = self.model
        stamp = _stamp(t)
        by_body: dict[int, dict[str, list[Any]]] = {}
        for g in range(m.ngeom):
            if g in (self.part_geom, self.pad_geom) or int(m.geom_bodyid[g]) == 0 or m.geom_rgba[g, 3] == 0:
                continue
            prims = by_body.setdefault(int(m.geom_bodyid[g]), {})
            for kind, prim in _geom_primitives(m, g):
                prims.setdefault(kind, []).append(prim)
        ents = [fm.SceneEntity(timestamp=stamp, frame_id=self.frame_names[b], id=f"arm/{self.frame_names[b]}",
                               frame_locked=True, **prims) for b, prims in sorted(by_body.items())]
        if self.pad_geom >= 0:
            b = int(m.geom_bodyid[self.pad_geom])
            ents.append(fm.SceneEntity(timestamp=stamp, frame_id=self.frame_names[b], id="pad", frame_locked=True,
                                       **_group(_geom_primitives(m, self.pad_geom, alpha=1.0))))
        if self.part is not None:
            ents.append(_surface_entity(self.part, "part", fm.Color(r=0.72, g=0.74, b=0.78, a=1.0), stamp))
            told = self._told_entity(stamp)
            if told is not None:
                ents.append(told)
        return fm.SceneUpdate(entities=ents)


def force_of(row: Mapping[str, Any]) -> float:
    """The force the arrow shows (N): the row's true contact force, else (a robot) the measured."""
    F = float(np.ravel(row.get("F_true", math.nan))[0])
    return F if F == F else float(np.ravel(row.get("F", math.nan))[0])


def _quat(wxyz: Any) -> Any:
    x, y, z, w = _quat_xyzw(wxyz)
    return _messages().Quaternion(x=x, y=y, z=z, w=w)


def _pose(pos: Any, quat_wxyz: Any) -> Any:
    fm = _messages()
    return fm.Pose(position=fm.Vector3(x=float(pos[0]), y=float(pos[1]), z=float(pos[2])), orientation=_quat(quat_wxyz))


def _group(prims: list[tuple[str, Any]]) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {}
    for kind, prim in prims:
        out.setdefault(kind, []).append(prim)
    return out


def _geom_primitives(m: Any, g: int, alpha: float | None = None) -> list[tuple[str, Any]]:
    """A MuJoCo geom as Foxglove primitives on its body's frame: sphere, capsule (a cylinder and two
    spheres), cylinder, box, ellipsoid (a scaled sphere), mesh (a triangle list). Planes and
    height fields are not drawn here (the part is drawn from its surface)."""
    fm = _messages()
    kind = int(m.geom_type[g])
    size, pos, quat = m.geom_size[g], m.geom_pos[g], m.geom_quat[g]
    r, gg, b, a = (float(c) for c in m.geom_rgba[g])
    color = fm.Color(r=r, g=gg, b=b, a=a if alpha is None else alpha)
    pose = _pose(pos, quat)
    if kind == _SPHERE:
        d = 2 * float(size[0])
        return [("spheres", fm.SpherePrimitive(pose=pose, size=fm.Vector3(x=d, y=d, z=d), color=color))]
    if kind == _ELLIPSOID:
        return [("spheres", fm.SpherePrimitive(pose=pose, size=fm.Vector3(x=2 * float(size[0]), y=2 * float(size[1]),
                                                                          z=2 * float(size[2])), color=color))]
    if kind in (_CYLINDER, _CAPSULE):
        rr, h = float(size[0]), float(size[1])
        out = [("cylinders", fm.CylinderPrimitive(pose=pose, size=fm.Vector3(x=2 * rr, y=2 * rr, z=2 * h),
                                                  bottom_scale=1.0, top_scale=1.0, color=color))]
        if kind == _CAPSULE:  # the end caps, at +-h along the geom's z
            axis = np.empty(3)
            import mujoco

            mujoco.mju_rotVecQuat(axis, np.array([0.0, 0.0, h]), np.asarray(quat, dtype=float))
            for sgn in (1.0, -1.0):
                c = np.asarray(pos, dtype=float) + sgn * axis
                out.append(("spheres", fm.SpherePrimitive(pose=_pose(c, (1.0, 0.0, 0.0, 0.0)),
                                                          size=fm.Vector3(x=2 * rr, y=2 * rr, z=2 * rr), color=color)))
        return out
    if kind == _BOX:
        return [("cubes", fm.CubePrimitive(pose=pose, size=fm.Vector3(x=2 * float(size[0]), y=2 * float(size[1]),
                                                                      z=2 * float(size[2])), color=color))]
    if kind == _MESH and int(m.geom_dataid[g]) >= 0:
        mid = int(m.geom_dataid[g])
        v0, nv = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
        f0, nf = int(m.mesh_faceadr[mid]), int(m.mesh_facenum[mid])
        verts = m.mesh_vert[v0:v0 + nv]
        faces = m.mesh_face[f0:f0 + nf]
        pts = [fm.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in verts[faces.ravel()]]
        return [("triangles", fm.TriangleListPrimitive(pose=pose, points=pts, color=color))]
    return []


def _same_surface(a: Any, b: Any) -> bool:
    if (a.kind, a.position, a.yaw, a.length, a.width) != (b.kind, b.position, b.yaw, b.length, b.width):
        return False
    if a.kind == "curved":
        return a.radius == b.radius
    if a.kind == "complex":
        return a.amplitude == b.amplitude and (a.height_map is None) == (b.height_map is None) and (
            a.height_map is None or np.array_equal(a.height_map, b.height_map))
    return True


def _offset_point(part: Any, x: float, y: float, offset: float) -> tuple[float, float, float]:
    """The surface point above part-frame (x, y), ``offset`` (m) along its outward normal, in the
    part frame: where ``PolishingTask.frame`` puts the told surface."""
    f, (n0, n1, n2) = part.height_normal(x, y)
    return x + offset * n0, y + offset * n1, f + offset * n2


def _surface_entity(part: Any, name: str, color: Any, stamp: Any, offset: float = 0.0) -> Any:
    """The part's top surface as a triangle mesh in the world frame (``SURFACE_GRID`` points),
    ``offset`` m off it along its outward normal."""
    fm = _messages()
    nx, ny = SURFACE_GRID
    xs = np.linspace(-part.length / 2, part.length / 2, nx)
    ys = np.linspace(-part.width / 2, part.width / 2, ny)
    local = part.point if offset == 0.0 else (lambda x, y: _offset_point(part, x, y, offset))
    pts = [fm.Point3(x=p[0], y=p[1], z=p[2])
           for p in (part.to_world(local(float(x), float(y))) for y in ys for x in xs)]
    idx = []
    for j in range(ny - 1):  # two triangles per grid cell, by vertex index (row-major points)
        for i in range(nx - 1):
            a, b = j * nx + i, j * nx + i + 1
            c, d = b + nx, a + nx
            idx += (a, b, c, a, c, d)
    tri = fm.TriangleListPrimitive(pose=_pose((0, 0, 0), (1, 0, 0, 0)), points=pts, color=color, indices=idx)
    meta = [fm.KeyValuePair(key="kind", value=str(part.kind))]
    if offset != 0.0:
        meta.append(fm.KeyValuePair(key="offset", value=f"{offset:.6g} m"))
    return fm.SceneEntity(timestamp=stamp, frame_id=WORLD, id=name, frame_locked=False, triangles=[tri],
                          metadata=meta)

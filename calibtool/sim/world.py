"""Triangle-mesh worlds ray-cast with open3d's ``RaycastingScene`` (open3d.t.geometry).

All coordinates are in the world frame, metres, floor at z = 0. A :class:`World` is built once from a
:class:`~calibtool.sim.specs.WorldSpec`; :meth:`World.cast` casts any batch of rays in one call, and
with the rays' times also against the walking people (:mod:`calibtool.sim.people`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from calibtool.errors import SimulationError
from calibtool.sim.people import People
from calibtool.sim.specs import BoxSpec, CylinderSpec, PlaneSpec, WorldSpec


@dataclass(frozen=True)
class Mesh:
    """One surface: vertices (V, 3) float64 m, triangles (F, 3) int32, reflectivity in [0, 1]."""

    name: str
    vertices: NDArray[np.float64]
    triangles: NDArray[np.int32]
    reflectivity: float
    is_obstacle: bool


@dataclass(frozen=True)
class RayHits:
    """Result of casting K rays: ``range_m`` (K,) float32 (inf = no hit, in units of the direction
    length), ``cos_incidence`` (K,) float32 in [0, 1], ``reflectivity`` (K,) float32 (0 for misses)."""

    range_m: NDArray[np.float32]
    cos_incidence: NDArray[np.float32]
    reflectivity: NDArray[np.float32]


def _quad(
    center: NDArray[np.float64], u: NDArray[np.float64], v: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    """Rectangle with half-axes u, v around center: 4 vertices, 2 triangles (ray hits are two-sided)."""
    verts = np.array([center - u - v, center + u - v, center + u + v, center - u + v])
    tris = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32)
    return verts, tris


def _box(spec: BoxSpec) -> Mesh:
    m = o3d.geometry.TriangleMesh.create_box(*spec.size_m)
    verts = np.asarray(m.vertices) - 0.5 * np.asarray(spec.size_m)
    R = Rotation.from_euler("xyz", spec.rotation_rpy_rad).as_matrix()
    verts = verts @ R.T + np.asarray(spec.center_m)
    return Mesh(spec.name or "box", verts, np.asarray(m.triangles, dtype=np.int32), spec.reflectivity, True)


def _cylinder(spec: CylinderSpec) -> Mesh:
    m = o3d.geometry.TriangleMesh.create_cylinder(
        spec.radius_m, spec.height_m, resolution=spec.segments, split=1
    )
    verts = np.asarray(m.vertices) + np.asarray(spec.base_center_m) + np.array([0.0, 0.0, spec.height_m / 2])
    return Mesh(
        spec.name or "cylinder", verts, np.asarray(m.triangles, dtype=np.int32), spec.reflectivity, True
    )


def _plane(spec: PlaneSpec) -> Mesh:
    n = np.asarray(spec.normal, float)
    n /= np.linalg.norm(n)
    ref = np.array([0.0, 0.0, 1.0])
    u = np.cross(n, ref)
    if np.linalg.norm(u) < 1e-6:  # horizontal panel: u along x
        u = np.array([1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    verts, tris = _quad(np.asarray(spec.center_m, float), u * spec.size_m[0] / 2, v * spec.size_m[1] / 2)
    return Mesh(spec.name or "plane", verts, tris, spec.reflectivity, True)


def world_meshes(spec: WorldSpec) -> list[Mesh]:
    """All surfaces of a world: floor, ceiling, enclosure walls, objects."""
    meshes: list[Mesh] = []
    fx, fy = spec.floor.size_m
    fc = np.array([*spec.floor.center_m, 0.0])
    v, t = _quad(fc, np.array([fx / 2, 0, 0]), np.array([0, fy / 2, 0]))
    meshes.append(Mesh("floor", v, t, spec.floor.reflectivity, False))
    if spec.ceiling is not None:
        cx, cy = spec.ceiling.size_m or spec.floor.size_m
        cxy = spec.ceiling.center_m or spec.floor.center_m
        v, t = _quad(
            np.array([*cxy, spec.ceiling.height_m]), np.array([cx / 2, 0, 0]), np.array([0, cy / 2, 0])
        )
        meshes.append(Mesh("ceiling", v, t, spec.ceiling.reflectivity, False))
    if spec.enclosure is not None:
        e = spec.enclosure
        lx, ly = e.size_m
        th = e.thickness_m
        x0, y0 = e.center_m
        walls = [
            ("wall_+x", (x0 + lx / 2 + th / 2, y0, e.height_m / 2), (th, ly + 2 * th, e.height_m)),
            ("wall_-x", (x0 - lx / 2 - th / 2, y0, e.height_m / 2), (th, ly + 2 * th, e.height_m)),
            ("wall_+y", (x0, y0 + ly / 2 + th / 2, e.height_m / 2), (lx, th, e.height_m)),
            ("wall_-y", (x0, y0 - ly / 2 - th / 2, e.height_m / 2), (lx, th, e.height_m)),
        ]
        for name, c, s in walls:
            meshes.append(
                _box(BoxSpec(type="box", name=name, center_m=c, size_m=s, reflectivity=e.reflectivity))
            )
    for obj in spec.objects:
        if isinstance(obj, BoxSpec):
            meshes.append(_box(obj))
        elif isinstance(obj, CylinderSpec):
            meshes.append(_cylinder(obj))
        else:
            meshes.append(_plane(obj))
    return meshes


def _scene(meshes: list[Mesh]) -> tuple[o3d.t.geometry.RaycastingScene, list[int]]:
    scene = o3d.t.geometry.RaycastingScene()
    ids = []
    for m in meshes:
        ids.append(
            scene.add_triangles(
                o3d.core.Tensor.from_numpy(np.ascontiguousarray(m.vertices, dtype=np.float32)),
                o3d.core.Tensor.from_numpy(np.ascontiguousarray(m.triangles, dtype=np.uint32)),
            )
        )
    return scene, ids


class World:
    """A ray-castable world (one ``RaycastingScene``) plus an obstacles-only scene for collisions.

    ``people``: the walkers seen by :meth:`cast`; None = the spec's ``people`` list (a ``crowd``
    is generated by :func:`calibtool.sim.people.resolve_people`, which needs the seed and the
    robot's path: the engine passes its result). People are not obstacles for :meth:`check_path`.
    """

    def __init__(self, spec: WorldSpec, nthreads: int = 0, people: People | None = None) -> None:
        self.spec = spec
        self.people = people if people is not None else People(tuple(spec.people))
        #: threads per cast (0 = all cores); the engine casts on a worker beside the writer and uses 1
        self.nthreads = nthreads
        self.meshes = world_meshes(spec)
        self._scene, ids = _scene(self.meshes)
        refl = np.zeros(max(ids) + 2, dtype=np.float32)
        for gid, m in zip(ids, self.meshes, strict=True):
            refl[gid] = m.reflectivity
        self._reflectivity = refl
        obstacles = [m for m in self.meshes if m.is_obstacle]
        self._obstacles = _scene(obstacles)[0] if obstacles else None

    def cast(
        self,
        origins: NDArray[np.floating],
        directions: NDArray[np.floating],
        *,
        with_surface: bool = True,
        times_ns: NDArray[np.int64] | int | None = None,
    ) -> RayHits:
        """Cast K rays in one call: origins (K, 3) and directions (K, 3), world frame.

        ``range_m`` is in units of each direction's length. With ``with_surface`` False only the
        ranges are computed (``cos_incidence`` and ``reflectivity`` are left zero). ``times_ns``
        (K,) or one time, ns from the log start: the rays also meet the people where they are then
        (the nearer hit wins); None = the static meshes only.
        """
        hits = self._cast_static(origins, directions, with_surface)
        if times_ns is None or not self.people:
            return hits
        ph = self.people.intersect(origins, directions, times_ns)
        nearer = ph.range_m < hits.range_m
        if not nearer.any():
            return hits
        rng = hits.range_m.copy()
        rng[nearer] = ph.range_m[nearer]
        if not with_surface:
            return RayHits(rng, hits.cos_incidence, hits.reflectivity)
        cos = hits.cos_incidence.copy()
        refl = hits.reflectivity.copy()
        cos[nearer] = ph.cos_incidence[nearer]
        refl[nearer] = ph.reflectivity[nearer]
        return RayHits(rng, cos, refl)

    def _cast_static(
        self, origins: NDArray[np.floating], directions: NDArray[np.floating], with_surface: bool
    ) -> RayHits:
        rays = np.empty((len(origins), 6), dtype=np.float32)
        rays[:, :3] = origins
        rays[:, 3:] = directions
        ans = self._scene.cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=self.nthreads)
        t_hit = ans["t_hit"].numpy()
        if not with_surface:
            zero = np.zeros(len(t_hit), dtype=np.float32)
            return RayHits(t_hit, zero, zero)
        gid = ans["geometry_ids"].numpy()
        hit = np.isfinite(t_hit)
        normals = ans["primitive_normals"].numpy()
        cos = np.abs(np.einsum("ij,ij->i", normals, rays[:, 3:]))
        cos[~hit] = 0.0
        refl = self._reflectivity[np.where(hit, gid, len(self._reflectivity) - 1)]
        return RayHits(t_hit, cos, refl)

    def clearance_m(self, points_xyz: NDArray[np.floating]) -> NDArray[np.float32]:
        """Distance (K,) from world points (K, 3) to the nearest obstacle (walls, objects), metres."""
        if self._obstacles is None:
            return np.full(len(points_xyz), np.inf, dtype=np.float32)
        q = o3d.core.Tensor.from_numpy(np.ascontiguousarray(points_xyz, dtype=np.float32))
        return self._obstacles.compute_distance(q).numpy()

    def check_path(
        self, xy_m: NDArray[np.float64], stamps_s: NDArray[np.float64], footprint_radius_m: float
    ) -> None:
        """Raise :class:`SimulationError` when the footprint circle at (K, 2) positions meets an obstacle.

        The body is probed at 0.1, 0.5 and 1.0 m above the floor.
        """
        if len(xy_m) == 0:
            return
        heights = (0.1, 0.5, 1.0)
        pts = np.concatenate([np.column_stack([xy_m, np.full(len(xy_m), h)]) for h in heights])
        dist = self.clearance_m(pts).reshape(len(heights), -1).min(axis=0)
        bad = np.flatnonzero(dist < footprint_radius_m)
        if len(bad):
            k = int(bad[0])
            raise SimulationError(
                f"the motion drives the robot into an obstacle of world '{self.spec.name}' at t = "
                f"{stamps_s[k]:.2f} s, position ({xy_m[k, 0]:.2f}, {xy_m[k, 1]:.2f}) m (clearance"
                f" {dist[k]:.2f} m < footprint radius {footprint_radius_m} m); change the start_pose or"
                " the motion, or set check_collisions: false"
            )

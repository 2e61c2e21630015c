"""People walking through a world: vertical cylinders on floor segments, ray-cast analytically.

open3d's ``RaycastingScene`` holds the static meshes only; a person moves during a LiDAR sweep, so
each ray is intersected in numpy with every person's cylinder at the ray's own time and the nearer of
the world hit and the person hit is kept (:meth:`calibtool.sim.world.World.cast`). Times are ns from
the log start; coordinates are world frame, metres, floor at z = 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibtool.errors import SimulationError
from calibtool.sim.specs import CrowdSpec, PersonSpec, WorldSpec


def person_xy(person: PersonSpec, t_ns: NDArray[np.int64] | int) -> NDArray[np.float64]:
    """Centre (K, 2) m of a person's cylinder at times (K,) ns (back and forth on its segment)."""
    t_s = np.atleast_1d(np.asarray(t_ns, dtype=np.float64)) * 1e-9
    a = np.asarray(person.start_xy_m, float)
    b = np.asarray(person.end_xy_m, float)
    leg_s = float(np.linalg.norm(b - a)) / person.speed_mps
    pause = person.pause_s
    phase = np.mod(np.maximum(t_s - person.start_s, 0.0), 2 * (leg_s + pause))
    u = np.select(
        [phase < leg_s, phase < leg_s + pause, phase < 2 * leg_s + pause],
        [phase / leg_s, np.ones_like(phase), 1.0 - (phase - leg_s - pause) / leg_s],
        default=0.0,
    )
    return a + u[:, None] * (b - a)


@dataclass(frozen=True)
class PersonHits:
    """Nearest person hit per ray: ``range_m`` (K,) float64 (inf = none, in units of each
    direction's length), ``cos_incidence`` (K,) and ``reflectivity`` (K,) (0 where no hit)."""

    range_m: NDArray[np.float64]
    cos_incidence: NDArray[np.float64]
    reflectivity: NDArray[np.float64]


def _cylinder_hit(
    person: PersonSpec,
    centre_xy: NDArray[np.float64],
    origins: NDArray[np.float64],
    dirs: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(range (K,), |cos incidence| (K,)) of rays against one cylinder (side and top), inf = miss.

    Rays starting inside the cylinder (the person walks through the sensor) do not see it.
    """
    r, h = person.radius_m, person.height_m
    rel = origins[:, :2] - centre_xy
    dxy = dirs[:, :2]
    a = np.einsum("ij,ij->i", dxy, dxy)
    b = 2.0 * np.einsum("ij,ij->i", dxy, rel)
    c = np.einsum("ij,ij->i", rel, rel) - r * r
    disc = b * b - 4.0 * a * c
    outside = c > 0
    side = outside & (disc >= 0) & (a > 1e-12)
    s_side = np.full(len(a), np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        s1 = (-b - np.sqrt(np.where(side, disc, 0.0))) / np.where(side, 2.0 * a, 1.0)
    z1 = origins[:, 2] + s1 * dirs[:, 2]
    side &= (s1 > 0) & (z1 >= 0) & (z1 <= h)
    s_side[side] = s1[side]
    # top disc at z = h, seen from above (a sensor higher than the head)
    s_top = np.full(len(a), np.inf)
    down = (dirs[:, 2] < 0) & (origins[:, 2] > h)
    with np.errstate(invalid="ignore", divide="ignore"):
        st = (h - origins[:, 2]) / np.where(down, dirs[:, 2], -1.0)
    p = rel + st[:, None] * dxy
    top = down & (np.einsum("ij,ij->i", p, p) <= r * r)
    s_top[top] = st[top]
    s = np.minimum(s_side, s_top)
    norm = np.sqrt(np.einsum("ij,ij->i", dirs, dirs))
    cos = np.zeros(len(a))
    on_side = side & (s_side <= s_top)
    if on_side.any():
        n_xy = (rel[on_side] + s_side[on_side, None] * dxy[on_side]) / r  # outward unit normal
        cos[on_side] = np.abs(np.einsum("ij,ij->i", n_xy, dxy[on_side])) / norm[on_side]
    on_top = top & (s_top < s_side)
    cos[on_top] = np.abs(dirs[on_top, 2]) / norm[on_top]
    return s, cos


@dataclass(frozen=True)
class People:
    """The walking people of a world (possibly none)."""

    persons: tuple[PersonSpec, ...]

    def __bool__(self) -> bool:
        return bool(self.persons)

    def intersect(
        self,
        origins: NDArray[np.floating],
        directions: NDArray[np.floating],
        times_ns: NDArray[np.int64] | int,
    ) -> PersonHits:
        """Nearest person hit of K rays: origins (K, 3), directions (K, 3), times (K,) or one time, ns."""
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        k = len(o)
        t = np.broadcast_to(np.asarray(times_ns, dtype=np.int64), (k,))
        best = np.full(k, np.inf)
        cos = np.zeros(k)
        refl = np.zeros(k)
        uniq, inverse = np.unique(t, return_inverse=True)  # LiDAR: one time per column
        for person in self.persons:
            centre = person_xy(person, uniq)[inverse]
            s, c = _cylinder_hit(person, centre, o, d)
            nearer = s < best
            best[nearer] = s[nearer]
            cos[nearer] = c[nearer]
            refl[nearer] = person.reflectivity
        return PersonHits(best, cos, refl)


def time_on_footprint_s(
    person: PersonSpec,
    robot_xy_m: NDArray[np.float64],
    t_ns: NDArray[np.int64],
    footprint_radius_m: float,
) -> float:
    """Time (s) the person's disc overlaps the robot's footprint disc, sampled at t_ns (K,) with the
    robot's positions (K, 2) there (each sample counts for the grid step)."""
    if len(t_ns) < 2:
        return 0.0
    gap = np.linalg.norm(person_xy(person, t_ns) - robot_xy_m, axis=1)
    step_s = float(np.median(np.diff(t_ns))) * 1e-9
    return float(np.count_nonzero(gap < footprint_radius_m + person.radius_m)) * step_s


def _draw_person(crowd: CrowdSpec, index: int, rng: np.random.Generator) -> PersonSpec:
    lo = np.asarray(crowd.area.min_xy_m, float)
    hi = np.asarray(crowd.area.max_xy_m, float)
    a = rng.uniform(lo, hi)
    b = rng.uniform(lo, hi)
    while math.dist(a, b) < crowd.min_segment_m:
        b = rng.uniform(lo, hi)
    return PersonSpec(
        name=f"crowd_{index}",
        start_xy_m=(float(a[0]), float(a[1])),
        end_xy_m=(float(b[0]), float(b[1])),
        speed_mps=float(rng.uniform(*crowd.speed_mps)),
        radius_m=crowd.radius_m,
        height_m=crowd.height_m,
        pause_s=float(rng.uniform(*crowd.pause_s)),
        reflectivity=crowd.reflectivity,
    )


def generate_crowd(
    crowd: CrowdSpec,
    rng: np.random.Generator,
    robot_xy_m: NDArray[np.float64] | None = None,
    t_ns: NDArray[np.int64] | None = None,
    footprint_radius_m: float = 0.0,
) -> list[PersonSpec]:
    """``crowd.count`` people; with the robot's path (K, 2) at t_ns (K,) each is kept off its footprint.

    Raises SimulationError when the area cannot hold a segment of ``min_segment_m``.
    """
    diag = math.dist(crowd.area.min_xy_m, crowd.area.max_xy_m)
    if diag < crowd.min_segment_m * 1.5:
        raise SimulationError(
            f"crowd area diagonal {diag:.2f} m is too small for segments of min_segment_m"
            f" {crowd.min_segment_m} m; enlarge the area or lower min_segment_m"
        )
    out = []
    for i in range(crowd.count):
        best = _draw_person(crowd, i, rng)
        if robot_xy_m is None or t_ns is None:
            out.append(best)
            continue
        best_on = time_on_footprint_s(best, robot_xy_m, t_ns, footprint_radius_m)
        for _ in range(crowd.attempts - 1):
            if best_on == 0.0:
                break
            cand = _draw_person(crowd, i, rng)
            on = time_on_footprint_s(cand, robot_xy_m, t_ns, footprint_radius_m)
            if on < best_on:
                best, best_on = cand, on
        out.append(best)
    return out


def resolve_people(
    world: WorldSpec,
    rng: np.random.Generator,
    robot_xy_m: NDArray[np.float64] | None = None,
    t_ns: NDArray[np.int64] | None = None,
    footprint_radius_m: float = 0.0,
) -> People:
    """The world's ``people`` plus its generated ``crowd`` (kept off the robot's path when given)."""
    persons: list[PersonSpec] = list(world.people)
    if world.crowd is not None:
        persons += generate_crowd(world.crowd, rng, robot_xy_m, t_ns, footprint_radius_m)
    return People(tuple(persons))


def people_record(
    people: Sequence[PersonSpec],
    robot_xy_m: NDArray[np.float64],
    t_ns: NDArray[np.int64],
    footprint_radius_m: float,
) -> list[dict[str, object]]:
    """Plain data of each person (truth file) with its ``time_on_footprint_s``."""
    return [
        {
            **p.model_dump(mode="json"),
            "time_on_footprint_s": time_on_footprint_s(p, robot_xy_m, t_ns, footprint_radius_m),
        }
        for p in people
    ]

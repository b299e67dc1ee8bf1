"""Fragment motion: ballistic flight under gravity, spinning or tumbling.

The centre of mass follows ``p(t) = p0 + v0 t + ½ g t²`` with ``g`` = :data:`GRAVITY_RIG_MM_S2`
(+Y of the rig frame). The orientation either turns at a constant angular velocity ``ω`` (rig
frame), ``R(t) = exp([ω]ₓ t) R0`` (a steady spin, as about a principal axis), or, in
``tumbling``, as a torque-free body of the fragment's own inertia does: constant angular
momentum, ``ω`` wandering over the body (:mod:`fragtrack.rigid_body`). Air drag is
neglected (a 0.25 g fragment at 5 m/s loses ~0.6 % of its speed in the 40 ms of a 500-frame
recording).

Trajectories are planned so that every fragment passes through the working volume in the
middle of the common field of view at a drawn time; fast fragments enter and leave the view
during the recording. In ``clean`` the silhouettes of any two fragments also stay at least a
gap apart in every camera in every frame (:mod:`fragtrack.synth.clearance`): the scenario of
separated, non-overlapping fragments for background subtraction. Spin by scenario: ``clean``
none, ``overlap``/``shadow``/``dust`` slow (1–5 rad/s), ``rotating`` and ``tumbling`` fast
(100–300 rad/s at ``t = 0``: 4–12 rad, i.e. 0.6–1.9 turns, in 500 frames at 12,500 fps;
0.5–1.4° per frame). Fragments
never interpenetrate: the bounding spheres of any two stay apart for the whole recording.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fragtrack.camera import project
from fragtrack.errors import GeometryError, InputError
from fragtrack.records import Rig
from fragtrack.rigid_body import check_inertia, torque_free_motion
from fragtrack.synth.clearance import Outline, hull, outline, separation_px
from fragtrack.synth.rig import GRAVITY_RIG_MM_S2, rotation_about
from fragtrack.synth.shapes import random_rotation

SPIN_RANGES_RAD_S: dict[str, tuple[float, float]] = {
    "clean": (0.0, 0.0),
    "overlap": (1.0, 5.0),
    "shadow": (1.0, 5.0),
    "dust": (1.0, 5.0),
    "rotating": (100.0, 300.0),
    "tumbling": (100.0, 300.0),
}
FAST_SCENARIOS = ("rotating", "tumbling")
SCENARIOS = tuple(SPIN_RANGES_RAD_S)
_CLEARANCE_MM = 1.0
_MAX_TRIES = 200
_CLEAN_TRIES = 100
"""Tries per fragment in ``clean`` before the whole plan is drawn again."""
_CLEAN_RESTARTS = 40
_INNER_SHRINK = 0.95
"""Barrel distortion shrinks the image by < 2 % in the corners; 5 % keeps the inner bound safe."""
_PHI = (1.0 + 5.0**0.5) / 2.0
_ICOSAHEDRON = np.array(
    [[0.0, a, b * _PHI] for a in (-1.0, 1.0) for b in (-1.0, 1.0)]
    + [[a, b * _PHI, 0.0] for a in (-1.0, 1.0) for b in (-1.0, 1.0)]
    + [[b * _PHI, 0.0, a] for a in (-1.0, 1.0) for b in (-1.0, 1.0)]
) / (_PHI**2 / 3.0**0.5)
"""(12, 3) icosahedron of unit inradius: scaled by R it contains the ball of radius R."""


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Ballistic motion of one fragment's centre of mass, spinning or tumbling.

    Attributes
    ----------
    position0_mm : (3,) ndarray
        Centre of mass at ``t = 0`` (rig frame).
    velocity0_mm_s : (3,) ndarray
        Its velocity at ``t = 0``.
    rotation0 : (3, 3) ndarray
        ``rig_from_object`` rotation at ``t = 0``.
    omega_rad_s : (3,) ndarray
        Angular velocity at ``t = 0`` in the rig frame; constant unless ``inertia`` is given.
    gravity_mm_s2 : (3,) ndarray
        Acceleration of the centre of mass.
    inertia : (3, 3) ndarray or None
        Inertia tensor in the object frame (any scale): the body turns torque-free. ``None``:
        a steady spin at ``omega_rad_s``.
    """

    position0_mm: np.ndarray
    velocity0_mm_s: np.ndarray
    rotation0: np.ndarray
    omega_rad_s: np.ndarray
    gravity_mm_s2: np.ndarray
    inertia: np.ndarray | None = None

    @property
    def spin_rad_s(self) -> float:
        """``|ω|`` at ``t = 0``."""
        return float(np.linalg.norm(self.omega_rad_s))

    def rotations(self, t_s: np.ndarray) -> np.ndarray:
        """(N, 3, 3) ``rig_from_object`` rotations at the (N,) times ``t_s``."""
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        if self.inertia is not None:
            return torque_free_motion(self.omega_rad_s, self.inertia, t, self.rotation0)[0]
        return np.stack([self.rotation(float(ti)) for ti in t]) if len(t) else np.zeros((0, 3, 3))

    def omegas(self, t_s: np.ndarray) -> np.ndarray:
        """(N, 3) angular velocity (rig frame) at the (N,) times ``t_s``."""
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        if self.inertia is not None:
            return torque_free_motion(self.omega_rad_s, self.inertia, t, self.rotation0)[1]
        return np.tile(self.omega_rad_s, (len(t), 1))

    def position(self, t_s: np.ndarray) -> np.ndarray:
        """(N, 3) centre of mass at the (N,) times ``t_s``."""
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))[:, None]
        return self.position0_mm + self.velocity0_mm_s * t + 0.5 * self.gravity_mm_s2 * t * t

    def velocity(self, t_s: np.ndarray) -> np.ndarray:
        """(N, 3) velocity of the centre of mass at the (N,) times ``t_s``."""
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))[:, None]
        return self.velocity0_mm_s + self.gravity_mm_s2 * t

    def rotation(self, t_s: float) -> np.ndarray:
        """(3, 3) ``rig_from_object`` rotation at time ``t_s``."""
        spin = self.spin_rad_s
        if spin == 0.0:
            return self.rotation0.copy()
        if self.inertia is not None:
            return self.rotations(np.array([t_s]))[0]
        return rotation_about(self.omega_rad_s, spin * float(t_s)) @ self.rotation0

    def rig_from_object(self, t_s: float) -> np.ndarray:
        """(4, 4) pose of the fragment at time ``t_s``."""
        matrix = np.eye(4)
        matrix[:3, :3] = self.rotation(t_s)
        matrix[:3, 3] = self.position(np.array([t_s]))[0]
        return matrix


def _direction(rng: np.random.Generator, max_angle_deg: float) -> np.ndarray:
    """A unit vector within ``max_angle_deg`` of +Y (downwards, as after an impact from above)."""
    cos_max = np.cos(np.deg2rad(max_angle_deg))
    cos_theta = rng.uniform(cos_max, 1.0)
    sin_theta = np.sqrt(1.0 - cos_theta**2)
    azimuth = rng.uniform(0.0, 2.0 * np.pi)
    return np.array([sin_theta * np.cos(azimuth), cos_theta, sin_theta * np.sin(azimuth)])


def _min_distance(a: Trajectory, b: Trajectory, duration_s: float) -> float:
    """Closest approach of two centres over ``[0, duration_s]`` (same gravity: linear)."""
    offset = a.position0_mm - b.position0_mm
    relative = a.velocity0_mm_s - b.velocity0_mm_s
    speed2 = float(relative @ relative)
    t = 0.0 if speed2 == 0.0 else float(np.clip(-(offset @ relative) / speed2, 0.0, duration_s))
    return float(np.linalg.norm(offset + relative * t))


def plan_trajectories(
    rng: np.random.Generator,
    rig: Rig,
    radii_mm: list[float],
    *,
    scenario: str,
    duration_s: float,
    working_point_mm: np.ndarray,
    speed_range_m_s: tuple[float, float] = (0.5, 5.0),
    working_half_size_mm: float = 35.0,
    frames: int = 500,
    hull_vertices_mm: list[np.ndarray] | None = None,
    gap_px: float = 8.0,
    spin_range_rad_s: tuple[float, float] | None = None,
    inertias: list[np.ndarray] | None = None,
) -> list[Trajectory]:
    """Plan one trajectory per fragment.

    Each fragment passes through a point drawn in a cube of ``±working_half_size_mm`` around
    the working point at a time drawn in the middle 70 % of the recording, moving in a direction
    within 60° of gravity at a speed drawn uniformly in ``speed_range_m_s``. In ``overlap``,
    fragments are paired: the second of a pair crosses the first's line of sight of one camera
    (alternating cameras between pairs) at the same time, just in front of or behind it, with
    the same velocity component along that line, so that their silhouettes overlap in that view
    while they stay apart in space. In ``rotating`` the speeds are kept below 1.5 m/s so that
    the fragments stay in view for most of the recording. In ``clean`` the same draws are
    accepted only when the new fragment's silhouette stays ``gap_px`` or more away from every
    placed fragment's in both cameras in every one of the ``frames`` frames (checked on the
    projected convex hulls, :mod:`fragtrack.synth.clearance`); the largest fragments are placed
    first, and a fragment that finds no place in 100 draws makes the whole plan start again
    (the same sizes, new draws). Fragments may enter and leave the view.

    Parameters
    ----------
    rng : numpy.random.Generator
    rig : Rig
        The cameras (their viewing directions define the overlaps).
    radii_mm : list of float
        Bounding radius of each fragment.
    scenario : str
        One of :data:`SCENARIOS`.
    duration_s : float
        Length of the recording (frames / fps).
    working_point_mm : (3,) ndarray
        Centre of the working volume, rig frame.
    speed_range_m_s : (float, float)
        Range of initial speeds.
    working_half_size_mm : float
        Half size of the cube the fragments pass through.
    frames : int
        Frames in ``duration_s``, at ``t = i · duration_s / frames`` (``clean`` checks each).
    hull_vertices_mm : list of (V, 3) ndarray, optional
        Each fragment's mesh vertices in its object frame (``clean``); without them a
        fragment is its bounding ball (an icosahedron around it), which is more conservative.
    gap_px : float
        Smallest distance between two silhouettes in either camera (``clean``), pixels.
    spin_range_rad_s : (2,) tuple of float, optional
        Spin rates drawn uniformly; default :data:`SPIN_RANGES_RAD_S` of the scenario.
    inertias : list of (3, 3) ndarray, optional
        Each fragment's inertia tensor in its object frame; required in ``tumbling``, where
        each turns torque-free from a random angular velocity.

    Returns
    -------
    list of Trajectory

    Raises
    ------
    GeometryError
        When the fragments cannot be placed (too many or too large for the working volume).
    """
    if scenario not in SPIN_RANGES_RAD_S:
        raise InputError(f"is {scenario!r}", field="scenario", expected=str(list(SCENARIOS)))
    if not duration_s > 0:
        raise InputError(f"is {duration_s}", field="duration_s", expected="a positive duration")
    low, high = speed_range_m_s
    if not 0 < low <= high:
        raise InputError(f"is {speed_range_m_s}", field="speed_range_m_s", expected="0 < lo ≤ hi")
    if scenario in FAST_SCENARIOS:
        high = max(low, min(high, 1.5))
    spin_low, spin_high = spin_range_rad_s or SPIN_RANGES_RAD_S[scenario]
    if not 0 <= spin_low <= spin_high:
        raise InputError(
            f"is {(spin_low, spin_high)}", field="spin_range_rad_s", expected="0 ≤ lo ≤ hi"
        )
    if scenario == "tumbling":
        if inertias is None or len(inertias) != len(radii_mm):
            raise InputError(
                f"has {0 if inertias is None else len(inertias)} entries",
                field="inertias",
                expected=f"one inertia tensor per fragment ({len(radii_mm)}) in tumbling",
            )
        inertias = [check_inertia(inertia, field="inertias") for inertia in inertias]
    centre = np.asarray(working_point_mm, dtype=np.float64)
    if scenario == "clean":
        if int(frames) != frames or frames < 1:
            raise InputError(f"is {frames}", field="frames", expected="an integer ≥ 1")
        if hull_vertices_mm is not None and len(hull_vertices_mm) != len(radii_mm):
            raise InputError(
                f"has {len(hull_vertices_mm)} entries",
                field="hull_vertices_mm",
                expected=f"one per fragment ({len(radii_mm)})",
            )
        if not gap_px >= 0:
            raise InputError(f"is {gap_px}", field="gap_px", expected="≥ 0")
        times = np.arange(int(frames)) * (duration_s / int(frames))
        bodies = [
            (_ICOSAHEDRON * radius, float(radius))
            if hull_vertices_mm is None
            else hull(hull_vertices_mm[index])
            for index, radius in enumerate(radii_mm)
        ]
        draw = _free_draw(rng, centre, working_half_size_mm, (low, high), duration_s)
        return _plan_clean(rig, radii_mm, bodies, times, duration_s, draw, float(gap_px))
    planned: list[Trajectory] = []
    for index, radius in enumerate(radii_mm):
        for _ in range(_MAX_TRIES):
            t_cross = rng.uniform(0.15, 0.85) * duration_s
            velocity = _direction(rng, 60.0) * rng.uniform(low, high) * 1000.0
            point = centre + rng.uniform(-working_half_size_mm, working_half_size_mm, 3)
            if scenario == "overlap" and index % 2 == 1:
                partner = planned[index - 1]
                camera = rig.cameras[(index // 2) % len(rig.cameras)]
                axis = camera.viewing_direction_rig
                t_cross = float(rng.uniform(0.35, 0.65) * duration_s)
                separation = radii_mm[index - 1] + radius + 2.0 * _CLEARANCE_MM
                lateral = np.cross(axis, rng.standard_normal(3))
                lateral *= rng.uniform(0.0, 0.4) * radius / np.linalg.norm(lateral)
                side = rng.choice([-1.0, 1.0])
                point = partner.position(np.array([t_cross]))[0] + side * separation * axis
                point = point + lateral - np.dot(lateral, axis) * axis
                partner_velocity = partner.velocity(np.array([t_cross]))[0]
                velocity = velocity + np.dot(partner_velocity - velocity, axis) * axis
                velocity = velocity - GRAVITY_RIG_MM_S2 * t_cross  # back to t = 0
            else:
                velocity = velocity - GRAVITY_RIG_MM_S2 * t_cross
            position0 = point - velocity * t_cross - 0.5 * GRAVITY_RIG_MM_S2 * t_cross**2
            spin = rng.uniform(spin_low, spin_high)
            axis_spin = rng.standard_normal(3)
            candidate = Trajectory(
                position0_mm=position0,
                velocity0_mm_s=velocity,
                rotation0=random_rotation(rng),
                omega_rad_s=spin * axis_spin / np.linalg.norm(axis_spin),
                gravity_mm_s2=GRAVITY_RIG_MM_S2.copy(),
                inertia=inertias[index] if scenario == "tumbling" else None,
            )
            clear = all(
                _min_distance(candidate, other, duration_s) > radius + radii_mm[j] + _CLEARANCE_MM
                for j, other in enumerate(planned)
            )
            if clear:
                planned.append(candidate)
                break
        else:
            raise GeometryError(
                f"could not place fragment {index + 1} clear of the others in {_MAX_TRIES} tries"
                " (too many or too large fragments for the working volume)"
            )
    return planned


def _free_draw(
    rng: np.random.Generator,
    centre: np.ndarray,
    half_size_mm: float,
    speeds_m_s: tuple[float, float],
    duration_s: float,
) -> Callable[[], Trajectory]:
    """A function drawing one non-spinning trajectory through the working volume."""

    def draw() -> Trajectory:
        t_cross = rng.uniform(0.15, 0.85) * duration_s
        velocity = _direction(rng, 60.0) * rng.uniform(*speeds_m_s) * 1000.0
        point = centre + rng.uniform(-half_size_mm, half_size_mm, 3)
        velocity = velocity - GRAVITY_RIG_MM_S2 * t_cross  # back to t = 0
        return Trajectory(
            position0_mm=point - velocity * t_cross - 0.5 * GRAVITY_RIG_MM_S2 * t_cross**2,
            velocity0_mm_s=velocity,
            rotation0=random_rotation(rng),
            omega_rad_s=np.zeros(3),
            gravity_mm_s2=GRAVITY_RIG_MM_S2.copy(),
        )

    return draw


@dataclass(frozen=True, eq=False)
class _Footprint:
    """One fragment in one camera over the recording: centre, inner disc, outline."""

    uv: np.ndarray  # (F, 2) projected centre of mass
    inside: np.ndarray  # (F,) centre in the image, in front of the camera
    inner_px: np.ndarray  # (F,) radius of a disc the silhouette surely covers
    outline: Outline | None


def _footprints(
    rig: Rig, trajectory: Trajectory, inner_mm: float, times: np.ndarray
) -> list[_Footprint]:
    centres = trajectory.position(times)
    result = []
    for camera in rig.cameras:
        uv, depth = project(camera, centres, return_depth=True)
        inside = (
            (depth > 0)
            & (uv[:, 0] >= 0)
            & (uv[:, 0] <= camera.width - 1)
            & (uv[:, 1] >= 0)
            & (uv[:, 1] <= camera.height - 1)
        )
        with np.errstate(divide="ignore"):
            inner = _INNER_SHRINK * min(camera.fx, camera.fy) * inner_mm / np.abs(depth)
        result.append(_Footprint(uv, inside, inner, None))
    return result


def _surely_touch(a: _Footprint, b: _Footprint, gap_px: float) -> bool:
    """Whether the discs the two silhouettes cover come within the gap in some frame."""
    both = a.inside & b.inside
    if not both.any():
        return False
    distance = np.linalg.norm(a.uv[both] - b.uv[both], axis=1)
    return bool(np.any(distance - a.inner_px[both] - b.inner_px[both] < gap_px))


def _plan_clean(
    rig: Rig,
    radii_mm: list[float],
    bodies: list[tuple[np.ndarray, float]],
    times: np.ndarray,
    duration: float,
    draw: Callable[[], Trajectory],
    gap_px: float,
) -> list[Trajectory]:
    """Place fragments, largest first, so that no two silhouettes come within ``gap_px``."""
    order = sorted(range(len(radii_mm)), key=lambda index: -radii_mm[index])
    for _ in range(_CLEAN_RESTARTS):
        planned: dict[int, Trajectory] = {}
        views: dict[int, list[_Footprint]] = {}
        for index in order:
            vertices, inner_mm = bodies[index]
            for _ in range(_CLEAN_TRIES):
                candidate = draw()
                if not all(
                    _min_distance(candidate, other, duration)
                    > radii_mm[index] + radii_mm[j] + _CLEARANCE_MM
                    for j, other in planned.items()
                ):
                    continue
                feet = _footprints(rig, candidate, inner_mm, times)
                if any(
                    _surely_touch(mine, theirs, gap_px)
                    for other in views.values()
                    for mine, theirs in zip(feet, other, strict=True)
                ):
                    continue
                centres = candidate.position(times)
                feet = [
                    _Footprint(
                        foot.uv,
                        foot.inside,
                        foot.inner_px,
                        outline(camera, vertices, candidate.rotation0, centres),
                    )
                    for foot, camera in zip(feet, rig.cameras, strict=True)
                ]
                if all(
                    separation_px(mine.outline, theirs.outline).min() >= gap_px
                    for other in views.values()
                    for mine, theirs in zip(feet, other, strict=True)
                ):
                    planned[index] = candidate
                    views[index] = feet
                    break
            else:
                break
        else:
            return [planned[index] for index in range(len(radii_mm))]
    raise GeometryError(
        f"could not place {len(radii_mm)} fragments with {gap_px:g} px between their"
        f" silhouettes in {_CLEAN_RESTARTS} plans (too many or too large for the view)"
    )

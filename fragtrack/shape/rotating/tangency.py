"""The free flight of a turning fragment from its two cameras' silhouettes alone.

:mod:`fragtrack.tracking.frontier` places a fragment that only translates by its epipolar
tangencies. A turning one also does, once its rotation is part of the model. In free flight
its centre of mass follows a parabola under gravity and it turns torque-free: a steady spin at
a constant angular velocity ω (rig frame; exact for a spin about a principal axis) or, in
general, a tumble at constant angular momentum (:mod:`fragtrack.rigid_body`):

    ``X(t) = X₀ + V₀ t + ½ g t²``,   ``R(t) = exp([ω]ₓ t)`` or Euler's equations from ``ω(0)``
    (``t`` from the reference frame).

In the object frame (rig axes at the reference frame, origin at the centre of mass), camera
``k`` at time ``tᵢ`` has its centre at ``Rᵢᵀ (C_k − Xᵢ)`` and its rays turned by ``Rᵢᵀ``. Any
two views of different instants then have a baseline, and the two outermost planes through it
that touch the object must be both views' outer epipolar tangents (the frontier's residuals,
mm at the object). The nine parameters ``(X₀, V₀, ω)`` of a steady spin (five more for a
tumble: the inertia's principal axes and two ratios of the second moments of mass about
them) are fitted to the tangencies of many views of both cameras (robust least squares).
Only the centre of mass follows a parabola while the body turns, so the fit places the
centre of mass itself, which the silhouette centroids cannot (they wobble with the spin),
and it gives the spin, the poses to carve with, and their covariance. It needs no texture,
so it works where SfM finds too few features.

The tangencies depend on ω with many local minima over a track that turns several times, so
the fit grows in time: a grid of ω (directions × rates) on a window short enough that the
fastest rate turns about one radian, local fits of the best few candidates, then the window
doubled about the reference frame, each fit started from the last, until it covers the
track; the candidate with the smallest robust cost wins. After each window, a silhouette
most of whose pairs miss while the other camera's of the same instant agrees (another
fragment merged into one view) is left out. A tumble is fitted the same way, from a steady
fit and the inertia of the body carved with it, and from starts whose spin is shifted along
that body's axis of least moment.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from fragtrack.camera import rig_to_camera
from fragtrack.config import TangencyConfig
from fragtrack.errors import GeometryError, InputError
from fragtrack.records import Camera
from fragtrack.rigid_body import integrate_motion
from fragtrack.shape.rotating.spin import SpinEstimate, spin_of
from fragtrack.tracking.free_flight import FreeFlight
from fragtrack.tracking.frontier import (
    baseline_basis,
    hull_rays,
    pair_conditioning,
    tangent_limits,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class TangencyMotion:
    """A turning fragment's free flight fitted to its epipolar tangencies.

    Attributes
    ----------
    reference_frame : int
        Frame of ``t = 0``: the object frame has the rig's axes there.
    fps : float
    position_mm, velocity_mm_s, omega_rad_s : (3,) ndarray
        ``X₀``, ``V₀`` and ω at the reference frame (rig frame).
    gravity_mm_s2 : (3,) ndarray
    covariance : (9, 9) or (14, 14) ndarray
        Of ``(X₀, V₀, ω)`` (and of a tumble's inertia parameters): robust (clustered by view,
        since one contour's noise enters all its pairs).
    rms_mm : float
        Robust scale of the tangency residuals (mm at the object).
    pixel_mm : float
        One pixel at the fragment's depth (mm), for judging ``rms_mm``.
    pairs : int
        Pairs of views in the final fit.
    frames : (K,) ndarray of int
        Frames whose views made the final fit.
    inertia : (3, 3) ndarray or None
        A tumble's fitted inertia tensor in the object frame, of unknown scale (only the
        ratios of its moments act on the rotation); ``None`` for a steady spin.
    stages : tuple of (float, float)
        Each window of the growing fit: its half-length (s) and the best fit's robust
        residual scale (mm): where a steady spin stops explaining a tumble.
    stage_fits : tuple of ndarray
        Each window's best ``θ`` (as ``stages``): a tumble starts from the last steady one
        that holds.
    excluded : tuple of (int, str)
        ``(frame, camera id)`` of the silhouettes that disagree with the motion while the
        other camera's of the same instant agrees (``TangencyConfig.disagree_px``): left out
        of the fit, the carving and the check.
    """

    reference_frame: int
    fps: float
    position_mm: np.ndarray
    velocity_mm_s: np.ndarray
    omega_rad_s: np.ndarray
    gravity_mm_s2: np.ndarray
    covariance: np.ndarray
    rms_mm: float
    pixel_mm: float
    pairs: int
    frames: np.ndarray
    inertia: np.ndarray | None = None
    stages: tuple[tuple[float, float], ...] = ()
    stage_fits: tuple[np.ndarray, ...] = ()
    excluded: tuple[tuple[int, str], ...] = ()

    def times_s(self, frames: np.ndarray) -> np.ndarray:
        """Times of frames from the reference frame."""
        return (np.asarray(frames, dtype=np.float64) - self.reference_frame) / self.fps

    def centres_mm(self, frames: np.ndarray) -> np.ndarray:
        """(N, 3) centre of mass at the frames (rig frame)."""
        t = self.times_s(frames)[:, None]
        return (
            self.position_mm + self.velocity_mm_s * t + 0.5 * self.gravity_mm_s2 * t * t
        ).reshape(-1, 3)

    def rotations(self, frames: np.ndarray) -> np.ndarray:
        """(N, 3, 3) ``rig_from_object`` at the frames."""
        t = np.atleast_1d(self.times_s(frames))
        if self.inertia is not None:
            return integrate_motion(self.omega_rad_s, self.inertia, t)[0]
        return Rotation.from_rotvec(np.outer(t, self.omega_rad_s)).as_matrix().reshape(-1, 3, 3)

    def omegas(self, frames: np.ndarray) -> np.ndarray:
        """(N, 3) angular velocity at the frames (rig frame)."""
        t = np.atleast_1d(self.times_s(frames))
        if self.inertia is not None:
            return integrate_motion(self.omega_rad_s, self.inertia, t)[1]
        return np.tile(self.omega_rad_s, (len(t), 1))

    def free_flight(self, t0_s: float, reference_t_s: float) -> FreeFlight:
        """The fit as a :class:`~fragtrack.tracking.free_flight.FreeFlight` at launch time
        ``t0_s`` (the track's clock; ``reference_t_s``: the reference frame's time on it)."""
        tau = float(t0_s) - float(reference_t_s)
        position = self.position_mm + self.velocity_mm_s * tau + 0.5 * self.gravity_mm_s2 * tau**2
        propagate = np.block([[np.eye(3), tau * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])
        return FreeFlight(
            t0_s=float(t0_s),
            position_mm=position,
            velocity_mm_s=self.velocity_mm_s + self.gravity_mm_s2 * tau,
            acceleration_mm_s2=self.gravity_mm_s2.copy(),
            covariance=propagate @ self.covariance[:6, :6] @ propagate.T,
            wobble_rad_s=float("nan"),
            wobble_mm=0.0,
            residual_mm=self.rms_mm,
            frames=len(self.frames),
        )

    def spin(self) -> SpinEstimate:
        """Rate and axis of ω with their standard uncertainties. A tumble's rate is the mean
        ``|ω|`` over the fitted frames and its axis the angular momentum's, which stays put;
        their uncertainties are those of ω at the reference frame."""
        covariance = self.covariance[6:9, 6:9]
        if self.inertia is None:
            return spin_of(self.omega_rad_s, covariance, float("nan"), len(self.frames))
        momentum = self.inertia @ self.omega_rad_s
        axis = spin_of(momentum, self.inertia @ covariance @ self.inertia.T, float("nan"), 0)
        rate = spin_of(self.omega_rad_s, covariance, float("nan"), len(self.frames))
        mean_rate = float(np.mean(np.linalg.norm(self.omegas(self.frames), axis=1)))
        return dataclasses.replace(
            rate, rate_rad_s=mean_rate, axis=axis.axis, axis_sigma_deg=axis.axis_sigma_deg
        )


@dataclass(frozen=True, eq=False)
class _Views:
    """Convex-hull rays of the views of some frames, padded to one length."""

    times: np.ndarray  # (V,) s from the reference frame
    camera: np.ndarray  # (V,) index into the camera centres
    rays: np.ndarray  # (V, M, 3) unit rays, rig frame
    slot: np.ndarray  # (V,) frame slot


def _views(
    rays_by_frame: list[list[np.ndarray]],
    slots: np.ndarray,
    times: np.ndarray,
    excluded: np.ndarray | None = None,
) -> _Views:
    """The views of frame slots ``slots`` (both cameras each, but those ``excluded``: a
    (S, K) mask over all slots and cameras)."""
    keep = [
        (s, k)
        for s in slots
        for k in range(len(rays_by_frame[s]))
        if excluded is None or not excluded[s, k]
    ]
    rays = [rays_by_frame[s][k] for s, k in keep]
    slot = np.array([s for s, _ in keep], dtype=np.int64)
    camera = np.array([k for _, k in keep], dtype=np.int64)
    width = max(len(r) for r in rays)
    padded = np.empty((len(rays), width, 3))
    for v, r in enumerate(rays):
        padded[v, : len(r)] = r
        padded[v, len(r) :] = r[0]  # a repeated ray changes neither limit
    return _Views(times[slot], camera, padded, slot)


def _disagreeing(
    problem: _Problem,
    theta: np.ndarray,
    conditions: dict[str, float],
    miss_mm: float,
    share: float,
) -> np.ndarray:
    """(V,) which views disagree with ``θ``: more than ``share`` of their usable pairs miss
    by over ``miss_mm`` while the other camera's view of the same instant does not (a wrong
    pose spoils both views of an instant, a silhouette merged with another fragment only its
    own). None where that would leave out a third of the views or more: then the motion is
    wrong, not the silhouettes."""
    views = problem.views
    count = len(views.times)
    ok = problem.usable(theta, conditions)
    v1, v2 = problem.v1[ok], problem.v2[ok]
    none = np.zeros(count, dtype=bool)
    if len(v1) == 0:
        return none
    r, _, _ = problem.residuals(theta, v1, v2)
    miss = (np.abs(r).max(axis=1) > miss_mm).astype(np.float64)
    pairs = np.bincount(v1, minlength=count) + np.bincount(v2, minlength=count)
    misses = np.bincount(v1, miss, count) + np.bincount(v2, miss, count)
    wrong = misses > share * np.maximum(pairs, 1)
    partner_right = np.zeros(count, dtype=bool)
    for instant in np.unique(problem.instant):
        members = np.flatnonzero(problem.instant == instant)
        for v in members:
            others = members[views.camera[members] != views.camera[v]]
            partner_right[v] = bool(np.any(~wrong[others] & (pairs[others] > 0)))
    flagged = wrong & partner_right & (pairs > 0)
    if flagged.sum() * 3 >= count:
        return none
    return flagged


Inertia = tuple[np.ndarray, np.ndarray]
"""A tumble's starting inertia: (3, 3) principal axes (columns) and (3,) second moments of
the mass about them (``sᵢ = Σ I / 2 − Iᵢ``)."""


def _second_moments(moments: np.ndarray) -> np.ndarray:
    """The (3,) second moments ``∫ xᵢ² dm`` of principal moments of inertia ``Iᵢ``, scaled
    to a largest of 1 and kept positive."""
    second = 0.5 * np.sum(moments) - moments
    second = second / np.max(second)
    return np.maximum(second, 1e-6)


def _inertia(theta: np.ndarray, start: Inertia) -> np.ndarray:
    """The inertia tensor of a tumble's ``θ``: ``A diag(Σs − s) Aᵀ`` with
    ``A = exp([a]ₓ) axes`` and second moments ``s = s₀ · exp(0, q₁, q₂)``,
    ``(a, q) = θ[9:14]``. Any ``θ`` gives the inertia of some body (a tensor of moments
    ``Iᵢ = sⱼ + sₖ`` obeys the triangle inequality)."""
    axes, second = start
    turned = Rotation.from_rotvec(theta[9:12]).as_matrix() @ axes
    scaled = second * np.exp(np.concatenate([[0.0], theta[12:14]]))
    return (turned * (np.sum(scaled) - scaled)) @ turned.T


class _Problem:
    """Tangency residuals of a set of views under a motion ``θ = (X₀, V₀, ω)`` of a steady
    spin or, given ``inertia`` (the start of :func:`_inertia`), ``θ = (X₀, V₀, ω, a, q)`` of
    a tumble. The pairs are all those of different instants, or only those with one of the
    views ``anchors`` ((V,) mask)."""

    def __init__(
        self,
        views: _Views,
        centres: np.ndarray,
        gravity: np.ndarray,
        inertia: Inertia | None = None,
        anchors: np.ndarray | None = None,
    ) -> None:
        self.views = views
        self.centres = centres
        self.gravity = gravity
        self.inertia = inertia
        self.size = 9 if inertia is None else 14
        self.instants, self.instant = np.unique(views.times, return_inverse=True)
        v1, v2 = np.triu_indices(len(views.times), 1)
        different = views.times[v1] != views.times[v2]  # one instant's pair says nothing
        if anchors is not None:
            different &= anchors[v1] | anchors[v2]
        self.v1, self.v2 = v1[different], v2[different]

    def _rotations(self, theta: np.ndarray) -> np.ndarray:
        if self.inertia is None:
            return Rotation.from_rotvec(np.outer(self.views.times, theta[6:9])).as_matrix()
        inertia = _inertia(theta, self.inertia)
        return integrate_motion(theta[6:9], inertia, self.instants)[0][self.instant]

    def _poses(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = self.views.times
        rotation = self._rotations(theta)
        position = theta[:3] + np.outer(t, theta[3:6]) + 0.5 * np.outer(t * t, self.gravity)
        centres = np.einsum("vji,vj->vi", rotation, self.centres[self.views.camera] - position)
        return rotation, centres

    def geometry(
        self, theta: np.ndarray, v1: np.ndarray, v2: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Object-frame rays (V, M, 3) of every view, and the (P, 3) baselines and towards
        vectors (view 1's centre to the object) of the pairs."""
        rotation, centres = self._poses(theta)
        rays = np.einsum("vmk,vkj->vmj", self.views.rays, rotation)
        return rays, centres[v2] - centres[v1], -centres[v1]

    def usable(self, theta: np.ndarray, conditions: dict[str, float]) -> np.ndarray:
        """Which of all pairs are well conditioned under ``θ``."""
        rays, b, towards = self.geometry(theta, self.v1, self.v2)
        same = self.views.camera[self.v1] == self.views.camera[self.v2]
        ok, _ = pair_conditioning(rays[self.v1], rays[self.v2], b, towards, same, **conditions)
        return ok

    def limits(
        self, theta: np.ndarray, v1: np.ndarray, v2: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Each pair's (P, 2) smallest and largest ray angles about its baseline in view 1
        and in view 2, the (P, 4) indices of the rays at them (view 1's, then view 2's),
        the (P,) distances from the baselines to the object and the (P,) baseline lengths."""
        rays, b, towards = self.geometry(theta, v1, v2)
        e1, e2, distance = baseline_basis(b, towards)
        limits1, index1 = tangent_limits(rays[v1], e1, e2)
        limits2, index2 = tangent_limits(rays[v2], e1, e2)
        length = np.linalg.norm(b, axis=1)
        return limits1, limits2, np.hstack([index1, index2]), distance, length

    def residuals(
        self, theta: np.ndarray, v1: np.ndarray, v2: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P, 2) residuals (mm at the object), the (P, 4) indices of the rays at the
        limits and the (P,) distances from the baselines to the object that turn angles
        into mm."""
        limits1, limits2, index, distance, _ = self.limits(theta, v1, v2)
        return (limits1 - limits2) * distance[:, None], index, distance

    def grid_cost(self, theta: np.ndarray, conditions: dict[str, float], scale_mm: float) -> float:
        """Mean robust cost of all pairs under ``θ``, the conditioning judged from the
        limits alone (fast, for the grid); inf where fewer than half the pairs are usable."""
        limits1, limits2, _, distance, length = self.limits(theta, self.v1, self.v2)
        half, span = conditions["max_half_angle"], conditions["max_span"]
        same = self.views.camera[self.v1] == self.views.camera[self.v2]
        ok = (distance > 0) & (~same | (length >= conditions["min_baseline_mm"]))
        for limits in (limits1, limits2):
            ok &= (limits[:, 0] > -half) & (limits[:, 1] < half)
            ok &= limits[:, 1] - limits[:, 0] < span
        if ok.sum() < max(9, 0.5 * len(ok)):
            return float("inf")
        r = (limits1[ok] - limits2[ok]) * distance[ok, None]
        return float(np.mean(_huber(r.ravel(), scale_mm)))

    def active_rays(self, v1: np.ndarray, v2: np.ndarray, index: np.ndarray) -> np.ndarray:
        """(P, 4, 3) rig-frame rays at the limits ``index`` (view 1's two, view 2's two)."""
        first = np.take_along_axis(self.views.rays[v1], index[:, :2, None], axis=1)
        second = np.take_along_axis(self.views.rays[v2], index[:, 2:, None], axis=1)
        return np.concatenate([first, second], axis=1)

    def active_residuals(
        self,
        theta: np.ndarray,
        v1: np.ndarray,
        v2: np.ndarray,
        active: np.ndarray,
        distance: np.ndarray,
    ) -> np.ndarray:
        """The residuals with the limits held at the rays ``active`` (for derivatives: a
        small step does not move a tangency to another hull vertex) and the distances held:
        they only turn angles into mm, and the origin's place along the spin axis, which
        the tangencies do not fix, would otherwise move them."""
        rotation, centres = self._poses(theta)
        b = centres[v2] - centres[v1]
        e1, e2, _ = baseline_basis(b, -centres[v1])
        turned = np.concatenate(
            [np.matmul(active[:, :2], rotation[v1]), np.matmul(active[:, 2:], rotation[v2])],
            axis=1,
        )
        along = np.matmul(turned, e1[:, :, None])[:, :, 0]
        across = np.matmul(turned, e2[:, :, None])[:, :, 0]
        angles = np.arctan(across / along)
        return (angles[:, :2] - angles[:, 2:]) * distance[:, None]


_STEPS = np.array([1e-3] * 3 + [1e-1] * 3 + [1e-2] * 3 + [1e-4] * 5)  # mm, mm/s, rad/s, 1


def _fit(
    problem: _Problem,
    theta: np.ndarray,
    prior: tuple[np.ndarray, np.ndarray],
    conditions: dict[str, float],
    scale_mm: float,
    rounds: int = 3,
    iterations: int = 8,
) -> tuple[np.ndarray, float, np.ndarray, np.ndarray, np.ndarray]:
    """Robust fit of ``θ`` from ``theta``: rounds of damped Gauss–Newton with Huber weights
    (IRLS), the pairs and their tangent rays chosen anew each round.

    ``prior`` is ``(θ_prior, σ_prior)``, a Gaussian term (``σ = inf``: none): it fixes what
    the tangencies leave free (the position along the spin axis: every point on the axis of
    a body turning steadily about it follows a parabola). Returns ``θ``, the robust cost
    per pair, the final pairs' view indices and the Jacobian of their residuals.
    """
    prior_theta, prior_sigma = prior
    information = _prior_information(prior_sigma, scale_mm)
    none = problem.v1[:0]
    v1 = v2 = none
    cost = np.inf
    for _ in range(rounds):
        ok = problem.usable(theta, conditions)
        if ok.sum() < 9:
            return theta, np.inf, none, none, np.zeros((0, problem.size))
        v1, v2 = problem.v1[ok], problem.v2[ok]
        r, index, distance = problem.residuals(theta, v1, v2)
        active = problem.active_rays(v1, v2, index)
        weights = np.minimum(1.0, scale_mm / np.maximum(np.abs(r.ravel()), 1e-12))

        def objective(x: np.ndarray, r: np.ndarray, weights=weights) -> float:
            d = x - prior_theta
            return float(np.sum(weights * r * r) + d @ information @ d)

        current = objective(theta, r.ravel())
        damping = 1e-3
        for _ in range(iterations):
            base, jac = _jacobian(problem, theta, v1, v2, active, distance)
            normal = jac.T @ (jac * weights[:, None]) + information
            gradient = jac.T @ (weights * base) + information @ (theta - prior_theta)
            while damping < 1e8:
                damped = normal + damping * np.diag(np.diag(normal))
                trial = theta - np.linalg.solve(damped, gradient)
                value = objective(
                    trial, problem.active_residuals(trial, v1, v2, active, distance).ravel()
                )
                if value < current:
                    break
                damping *= 10.0
            else:
                break
            improvement = current - value
            theta, current, damping = trial, value, max(damping / 10.0, 1e-6)
            if improvement < 1e-6 * current:
                break
        r, index, distance = problem.residuals(theta, v1, v2)
        active = problem.active_rays(v1, v2, index)
        cost = float(np.mean(_huber(r.ravel(), scale_mm)))
    _, jac = _jacobian(problem, theta, v1, v2, active, distance)
    return theta, cost, v1, v2, jac


def _jacobian(
    problem: _Problem,
    theta: np.ndarray,
    v1: np.ndarray,
    v2: np.ndarray,
    active: np.ndarray,
    distance: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The residuals (2P,) at ``θ`` and their (2P, n) derivatives, forward differences with
    the tangent rays held."""
    base = problem.active_residuals(theta, v1, v2, active, distance).ravel()
    jac = np.empty((len(base), len(theta)))
    for j in range(len(theta)):
        step = theta.copy()
        step[j] += _STEPS[j]
        jac[:, j] = (
            problem.active_residuals(step, v1, v2, active, distance).ravel() - base
        ) / _STEPS[j]
    return base, jac


def _huber(r: np.ndarray, scale: float) -> np.ndarray:
    a = np.abs(r) / scale
    return np.where(a <= 1.0, 0.5 * a * a, a - 0.5)


def _fibonacci_sphere(count: int) -> np.ndarray:
    """(count, 3) nearly even unit vectors over the whole sphere."""
    k = np.arange(count) + 0.5
    z = 1.0 - 2.0 * k / count
    phi = np.pi * (1.0 + np.sqrt(5.0)) * k
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def _grid_costs(
    problem: _Problem,
    start: np.ndarray,
    omegas: np.ndarray,
    conditions: dict[str, float],
    scale_mm: float,
) -> np.ndarray:
    """Mean robust cost of every candidate ω, the translation held at ``start``'s."""
    return np.array(
        [
            problem.grid_cost(np.concatenate([start[:6], omega]), conditions, scale_mm)
            for omega in omegas
        ]
    )


def _distinct(omegas: np.ndarray, costs: np.ndarray, count: int) -> list[np.ndarray]:
    """The ``count`` lowest-cost candidates, none within a quarter of its rate of a better
    one."""
    chosen: list[np.ndarray] = []
    for i in np.argsort(costs):
        if not np.isfinite(costs[i]) or len(chosen) == count:
            break
        omega = omegas[i]
        near = [np.linalg.norm(omega - c) < 0.25 * np.linalg.norm(c) for c in chosen]
        if not any(near):
            chosen.append(omega)
    return chosen


def _covariance(
    jac: np.ndarray,
    r: np.ndarray,
    v1: np.ndarray,
    v2: np.ndarray,
    scale_mm: float,
    views: int,
    information: np.ndarray,
) -> np.ndarray:
    """Sandwich covariance of the robust fit, its scores clustered by view: a pair's residual
    carries the contour noise of both its views, and a view is in many pairs. The prior's
    ``information`` (in the residuals' units) is in both bread and meat, so what the
    tangencies leave free keeps the prior's variance."""
    r = r.ravel()
    size = jac.shape[1]
    weights = np.minimum(1.0, scale_mm / np.maximum(np.abs(r), 1e-12))  # Huber's
    bread = np.linalg.pinv(jac.T @ (jac * weights[:, None]) + information)
    scores = (jac * (weights * r)[:, None]).reshape(len(v1), 2, size).sum(axis=1)  # per pair
    per_view = np.zeros((views, size))
    np.add.at(per_view, v1, scores)
    np.add.at(per_view, v2, scores)
    meat = per_view.T @ per_view - scores.T @ scores  # each pair sits in two clusters
    return bread @ (meat + information * scale_mm**2) @ bread


def _prior_information(prior_sigma: np.ndarray, scale_mm: float) -> np.ndarray:
    """The prior's (n, n) information in the residuals' units (none where ``σ = inf``)."""
    return np.diag((scale_mm / prior_sigma) ** 2)


def _block_jackknife(
    rays_by_frame: list[list[np.ndarray]],
    excluded: np.ndarray,
    slots: np.ndarray,
    times: np.ndarray,
    centres: np.ndarray,
    gravity: np.ndarray,
    theta: np.ndarray,
    prior: tuple[np.ndarray, np.ndarray],
    conditions: dict[str, float],
    scale_mm: float,
    config: TangencyConfig,
    inertia: Inertia | None,
) -> np.ndarray:
    """(n, n) delete-a-block jackknife covariance of ``θ``: the fit again without each of
    ``jackknife_blocks`` runs of consecutive frames. Contour errors that depend on the body's
    orientation are alike in neighbouring frames, which the per-view sandwich takes for
    independent; the spread over blocks sees them."""
    blocks = np.array_split(np.arange(len(slots)), min(config.jackknife_blocks, len(slots)))
    estimates = []
    for block in blocks:
        kept = np.delete(slots, block)
        views = _views(rays_by_frame, kept, times, excluded)
        refit = _fit(
            _Problem(views, centres, gravity, inertia), theta, prior, conditions, scale_mm, rounds=1
        )
        if np.isfinite(refit[1]):
            estimates.append(refit[0])
    if len(estimates) < 3:
        return np.full((len(theta), len(theta)), np.nan)
    estimates = np.asarray(estimates)
    deviation = estimates - estimates.mean(axis=0)
    count = len(estimates)
    return (count - 1) / count * deviation.T @ deviation


def _positions_parabola(
    times: np.ndarray, positions: np.ndarray, gravity: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``X₀, V₀`` of the parabola under gravity nearest the points (least squares)."""
    design = np.column_stack([np.ones_like(times), times])
    target = positions - 0.5 * np.outer(times * times, gravity)
    solution, *_ = np.linalg.lstsq(design, target, rcond=None)
    return solution[0], solution[1]


def _slots_within(times: np.ndarray, span_s: float, count: int) -> np.ndarray:
    """Up to ``count`` frame slots evenly spaced among those within ``span_s`` of 0."""
    inside = np.flatnonzero(np.abs(times) <= span_s + 1e-12)
    if len(inside) <= count:
        return inside
    return inside[np.unique(np.round(np.linspace(0, len(inside) - 1, count)).astype(int))]


def fit_tangency_motion(
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    positions_mm: Mapping[int, np.ndarray],
    cameras: Mapping[str, Camera],
    fps: float,
    gravity_mm_s2: np.ndarray,
    config: TangencyConfig | None = None,
    *,
    start: TangencyMotion | None = None,
    inertia: np.ndarray | None = None,
    max_span_s: float | None = None,
) -> TangencyMotion:
    """Fit a turning fragment's free flight to its epipolar tangencies (module docstring).

    Parameters
    ----------
    contours_by_frame : mapping of int to mapping of str to (N, 2) ndarray
        Per frame, per camera id, the distorted sub-pixel contour (px) of a whole silhouette.
    positions_mm : mapping of int to (3,) ndarray
        The track's triangulated positions (rig frame): the starting parabola.
    cameras : mapping of str to Camera
        The two cameras.
    fps : float
    gravity_mm_s2 : (3,) ndarray
        Gravity in the rig frame.
    config : TangencyConfig, optional
    start, inertia : TangencyMotion and (3, 3) ndarray, optional
        Fit a tumble instead of a steady spin: from the steady fit ``start`` of the same
        views and the inertia tensor (object frame) of the body carved with it.
    max_span_s : float, optional
        Grow the window only this far from the reference frame (s): the fit of the frames
        where a steady spin still holds.

    Raises
    ------
    InputError
        Not two cameras, a frame rate or gravity that is not finite, or only one of
        ``start`` and ``inertia``.
    GeometryError
        Too few frames with both silhouettes, or no candidate motion fits.
    """
    config = config or TangencyConfig()
    if len(cameras) != 2:
        raise InputError(f"has {len(cameras)} cameras", field="cameras", expected="two")
    if not np.isfinite(fps) or fps <= 0:
        raise InputError(f"is {fps}", field="fps", expected="> 0 frames per second")
    gravity = np.asarray(gravity_mm_s2, dtype=np.float64)
    if gravity.shape != (3,) or not np.all(np.isfinite(gravity)):
        raise InputError(f"is {gravity_mm_s2!r}", field="gravity_mm_s2", expected="(3,) finite")
    if (start is None) != (inertia is None):
        raise InputError(
            "is given without its partner",
            field="start" if start is not None else "inertia",
            expected="both a steady fit and the inertia for a tumble, or neither",
        )
    ids = list(cameras)
    frames = np.array(
        sorted(
            int(f)
            for f, views in contours_by_frame.items()
            if all(cid in views and len(views[cid]) >= 3 for cid in ids)
            and f in positions_mm
            and np.all(np.isfinite(positions_mm[f]))
        ),
        dtype=np.int64,
    )
    if len(frames) < config.min_frames:
        raise GeometryError(
            f"{len(frames)} frames with both silhouettes; the tangency fit needs "
            f"{config.min_frames}"
        )
    reference = int(frames[len(frames) // 2])
    if start is not None and start.reference_frame != reference:
        raise InputError(
            f"has reference frame {start.reference_frame}",
            field="start",
            expected=f"a fit of the same frames (reference frame {reference})",
        )
    times = (frames - reference) / float(fps)
    points = np.stack([np.asarray(positions_mm[int(f)], np.float64) for f in frames])
    x0, v0 = _positions_parabola(times, points, gravity)
    per_camera = [
        hull_rays(
            cameras[cid],
            [np.asarray(contours_by_frame[int(f)][cid], np.float64) for f in frames],
            config.smoothing,
        )
        for cid in ids
    ]
    rays_by_frame = [[per_camera[k][s] for k in range(len(ids))] for s in range(len(frames))]
    centres = np.array([cameras[cid].center_rig_mm for cid in ids])
    depth = float(np.mean([rig_to_camera(cameras[cid], x0[None])[0, 2] for cid in ids]))
    pixel_mm = depth / float(np.mean([cameras[cid].fx for cid in ids]))
    middle = contours_by_frame[reference]
    extent_px = max(float(np.ptp(np.asarray(middle[cid]), axis=0).max()) for cid in ids)
    size_mm = extent_px * pixel_mm
    scale_mm = config.huber_px * pixel_mm
    duration = float(times[-1] - times[0])
    prior_sigma = np.concatenate(
        [np.full(3, 0.5 * size_mm), np.full(3, size_mm / duration), np.full(3, np.inf)]
    )
    start_inertia: Inertia | None = None
    if inertia is not None:
        moments, axes = np.linalg.eigh(np.asarray(inertia, dtype=np.float64))
        if not moments[0] > 0:
            raise InputError(
                f"has principal moments {moments.tolist()}",
                field="inertia",
                expected="a positive definite inertia tensor",
            )
        start_inertia = (axes, _second_moments(moments))
        prior_sigma = np.concatenate(
            [
                prior_sigma,
                np.full(3, config.inertia_axes_sigma_rad),
                np.full(2, config.inertia_ratio_sigma),
            ]
        )
    prior = (np.concatenate([x0, v0, np.zeros(len(prior_sigma) - 6)]), prior_sigma)
    conditions = {
        "max_half_angle": np.radians(config.max_half_angle_deg),
        "max_span": np.radians(config.max_span_deg),
        "min_baseline_mm": config.min_baseline_mm,
    }

    excluded = np.zeros((len(frames), len(ids)), dtype=bool)
    miss_mm = config.disagree_px * pixel_mm

    def problem_within(span_s: float, count: int) -> _Problem:
        views = _views(rays_by_frame, _slots_within(times, span_s, count), times, excluded)
        return _Problem(views, centres, gravity, start_inertia)

    def screened(problem: _Problem, theta: np.ndarray) -> bool:
        """Leave out the views of ``problem`` that disagree with ``θ``; whether any were."""
        flagged = _disagreeing(problem, theta, conditions, miss_mm, config.disagree_share)
        excluded[problem.views.slot[flagged], problem.views.camera[flagged]] = True
        return bool(flagged.any())

    span = config.window_turn_rad / config.max_rate_rad_s
    if start is None:
        first = problem_within(span, config.grid_frames)
        rates = np.geomspace(config.min_rate_rad_s, config.max_rate_rad_s, config.rates)
        omegas = (rates[:, None, None] * _fibonacci_sphere(config.directions)[None]).reshape(-1, 3)
        costs = _grid_costs(first, prior[0], omegas, conditions, scale_mm)
        candidates = [
            np.concatenate([prior[0][:6], omega])
            for omega in _distinct(omegas, costs, config.candidates)
        ]
        if not candidates:
            raise GeometryError("no motion makes the tangencies of the first frames usable")
    else:
        # the steady fit, its spin also shifted along the body's axis of least moment where
        # it holds over part of the track only: an elongated body's silhouettes hardly
        # change as it turns about that axis, so a steady fit of a few milliseconds leaves
        # that part of ω the least certain. The window grows on from the steady fit's,
        # which its poses explain.
        rate = float(np.linalg.norm(start.omega_rad_s))
        whole = bool(start.stages) and start.stages[-1][0] >= float(np.max(np.abs(times)))
        shifts = 0 if whole else config.tumble_spin_steps
        steps = config.tumble_spin_step * np.arange(-shifts, shifts + 1)
        candidates = [
            np.concatenate(
                [
                    start.position_mm,
                    start.velocity_mm_s,
                    start.omega_rad_s + step * rate * start_inertia[0][:, 0],
                    np.zeros(5),
                ]
            )
            for step in steps
        ]
        if start.stages:
            span = max(span, start.stages[-1][0])
    spans = [span]
    longest = float(np.max(np.abs(times)))
    if max_span_s is not None:
        longest = min(longest, max(float(max_span_s), span))
    while spans[-1] < longest:
        spans.append(min(2.0 * spans[-1], longest))
    fits: list[tuple[np.ndarray, float, np.ndarray, np.ndarray, np.ndarray]] = []
    stages: list[tuple[float, float]] = []
    stage_fits: list[np.ndarray] = []
    for i, span_s in enumerate(spans):
        problem = problem_within(span_s, config.frames)
        starts = candidates if i == 0 else [f[0] for f in fits]
        if len(starts) > config.candidates:  # the best few of one quick round go on
            quick = [
                _fit(problem, theta, prior, conditions, scale_mm, rounds=1) for theta in starts
            ]
            order = np.argsort([f[1] for f in quick], kind="stable")[: config.candidates]
            starts = [quick[j][0] for j in order]
        fits = [_fit(problem, theta, prior, conditions, scale_mm) for theta in starts]
        best = min(f[1] for f in fits)
        if np.isfinite(best) and screened(problem, min(fits, key=lambda f: f[1])[0]):
            problem = problem_within(span_s, config.frames)
            fits = [_fit(problem, f[0], prior, conditions, scale_mm) for f in fits]
            best = min(f[1] for f in fits)
        if not np.isfinite(best):
            raise GeometryError(
                f"no candidate motion fits the tangencies within {span_s * 1e3:.1f} ms"
            )
        fits = sorted(
            (f for f in fits if f[1] <= config.keep_cost_ratio * best), key=lambda f: f[1]
        )[: config.candidates]
        leader = fits[0]
        r, _, _ = problem.residuals(leader[0], leader[2], leader[3])
        stages.append((float(span_s), 1.4826 * float(np.median(np.abs(r)))))
        stage_fits.append(leader[0].copy())
    theta, _, v1, v2, jac = min(fits, key=lambda f: f[1])
    r, _, _ = problem.residuals(theta, v1, v2)
    # every frame, for the carving, against the views of the fit
    every = _views(rays_by_frame, _slots_within(times, spans[-1], len(frames)), times, excluded)
    fitted = set(zip(problem.views.slot.tolist(), problem.views.camera.tolist(), strict=True))
    anchors = np.array(
        [(s, k) in fitted for s, k in zip(every.slot, every.camera, strict=True)], dtype=bool
    )
    screened(_Problem(every, centres, gravity, start_inertia, anchors), theta)
    rms = 1.4826 * float(np.median(np.abs(r)))
    covariance = _covariance(
        jac, r, v1, v2, scale_mm, len(problem.views.times), _prior_information(prior[1], scale_mm)
    )
    slots = _slots_within(times, spans[-1], config.frames)
    spread = _block_jackknife(
        rays_by_frame,
        excluded,
        slots,
        times,
        centres,
        gravity,
        theta,
        prior,
        conditions,
        scale_mm,
        config,
        start_inertia,
    )
    velocity = slice(3, 6)
    inflation = np.trace(spread[velocity, velocity]) / np.trace(covariance[velocity, velocity])
    if np.isfinite(inflation) and inflation > 1.0:
        covariance = covariance * inflation
    return TangencyMotion(
        reference_frame=reference,
        fps=float(fps),
        position_mm=theta[:3].copy(),
        velocity_mm_s=theta[3:6].copy(),
        omega_rad_s=theta[6:9].copy(),
        gravity_mm_s2=gravity,
        covariance=covariance,
        rms_mm=rms,
        pixel_mm=pixel_mm,
        pairs=len(v1),
        frames=frames[slots],
        inertia=None if start_inertia is None else _inertia(theta, start_inertia),
        stages=tuple(stages),
        stage_fits=tuple(stage_fits),
        excluded=tuple(
            (int(frames[s]), ids[k]) for s, k in zip(*np.nonzero(excluded), strict=True)
        ),
    )

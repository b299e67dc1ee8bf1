"""Free flight of a turning fragment from exact silhouettes in two asymmetric cameras.

An irregular rock (d_eq 19.7 mm, non-convex) turns at 300 rad/s about a tilted axis while its
centre of mass follows a parabola; its contours are the 0.5 iso-lines of supersampled
coverage maps in two deliberately asymmetric, distorted cameras, at frames dense near the
middle of a 20 ms track and sparser away from it (the fit grows its window from the middle).
One pixel is ~0.12 mm at the rock. The iso-line rounds corners differently in each view, so
a tangency residual carries ~0.01 mm; hundreds of pairs fix ω and the velocity far better
than the tolerances below (0.3 % of the rate, 0.2 % of the speed, 0.1 mm of the centre
across the spin axis), which leave room for the discretisation.
"""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from fragtrack.config import TangencyConfig
from fragtrack.errors import GeometryError, InputError
from fragtrack.rigid_body import torque_free_motion
from fragtrack.shape.rotating.tangency import fit_tangency_motion
from fragtrack.shape.rotating.tangency_shape import (
    _carve,
    reconstruct_by_tangency,
    tumble_measured,
)
from fragtrack.synth.shapes import rock
from tests.fixtures_cameras import asymmetric_cam0, asymmetric_cam1
from tests.shape.scenes import contours_of

G = np.array([0.0, 9810.0, 0.0])
FPS = 12_500.0
OFFSETS = (0, 1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 125)
OMEGA = 300.0 * np.array([0.6, -0.3, 0.74]) / np.linalg.norm([0.6, -0.3, 0.74])
MIDDLE = 125


def _motion(frames, start, velocity, rotation0):
    t = (np.asarray(frames) - MIDDLE) / FPS
    centres = start + velocity * t[:, None] + 0.5 * G * t[:, None] ** 2
    rotations = Rotation.from_rotvec(np.outer(t, OMEGA)) * rotation0
    return centres, rotations.as_matrix()


def _contours(cameras, mesh, frames, centres, rotations):
    out = {}
    for frame, centre, rotation in zip(frames, centres, rotations, strict=True):
        out.update({frame: contours_of(cameras, mesh, {frame: centre}, rotation)[frame]})
    return out


@pytest.fixture(scope="module")
def scene():
    cameras = {"cam0": asymmetric_cam0(), "cam1": asymmetric_cam1()}
    shape = rock(np.random.default_rng(3), 4000.0)
    frames = sorted({MIDDLE + s * o for o in OFFSETS for s in (-1, 1)})
    start = np.array([-4.0, -2.0, 300.0])
    velocity = np.array([900.0, -300.0, -400.0])
    rotation0 = Rotation.from_rotvec([0.4, 1.1, -0.2])
    centres, rotations = _motion(frames, start, velocity, rotation0)
    contours = _contours(cameras, shape.mesh, frames, centres, rotations)
    # the silhouette-centroid track: the centre plus a wobble that turns with the body
    offset = np.array([0.8, -0.5, 0.6])
    raw = centres + np.einsum("nij,j->ni", rotations, offset)
    return cameras, shape, frames, centres, velocity, contours, dict(zip(frames, raw, strict=True))


def test_the_tangencies_give_spin_velocity_and_centre_of_mass(scene):
    cameras, _, _, centres, velocity, contours, raw = scene
    motion = fit_tangency_motion(contours, raw, cameras, FPS, G)
    assert motion.reference_frame == MIDDLE
    rate = np.linalg.norm(motion.omega_rad_s)
    assert abs(rate / 300.0 - 1.0) < 0.003
    axis = motion.omega_rad_s / rate
    assert np.degrees(np.arccos(axis @ OMEGA / 300.0)) < 0.5
    assert np.linalg.norm(motion.velocity_mm_s - velocity) / np.linalg.norm(velocity) < 0.002
    # across the axis the centre of mass is fixed; along it, the tangencies leave it free
    error = motion.position_mm - centres[list(sorted(raw)).index(MIDDLE)]
    assert np.linalg.norm(error - (error @ axis) * axis) < 0.1
    sigma = np.sqrt(np.diag(motion.covariance))
    assert np.all(np.isfinite(sigma)) and motion.covariance.shape == (9, 9)
    assert np.all(np.abs(motion.velocity_mm_s - velocity) < 4.0 * sigma[3:6] + 0.5)
    assert motion.rms_mm / motion.pixel_mm < 0.3
    spin = motion.spin()
    assert spin.rate_rad_s == pytest.approx(rate) and spin.rate_sigma_rad_s > 0


def test_carving_with_the_fitted_poses_gives_the_volume_and_a_pose_per_frame(scene):
    cameras, shape, frames, centres, _, contours, raw = scene
    config = dataclasses.replace(TangencyConfig(), tumble_spin_steps=0)  # one tumble start
    result = reconstruct_by_tangency(contours, raw, cameras, FPS, G, config, voxels=64)
    assert result.method == "tangency" and result.motion is not None
    assert result.motion.inertia is None  # a steady spin is not taken for a tumble
    assert np.array_equal(result.frames, np.asarray(frames))
    assert result.rig_from_object.shape == (len(frames), 3, 3)
    # a hull of views from all around: at least the body, at most its convex hull (+ grid)
    true = shape.mesh.volume
    assert 0.98 * true < result.mesh.volume < 1.03 * shape.mesh.convex_hull.volume
    # the carved centroid fixes the centre along the axis: the centres are the body's
    assert np.max(np.linalg.norm(result.centres_rig_mm - centres, axis=1)) < 0.5
    assert abs(result.spin_rad_s / 300.0 - 1.0) < 0.003


def test_silhouettes_of_two_bodies_are_not_taken_for_one(scene):
    cameras, _, frames, centres, velocity, contours, raw = scene
    other = rock(np.random.default_rng(8), 4000.0)
    _, rotations = _motion(frames, centres[0], velocity, Rotation.identity())
    late = [f for f in frames if f > MIDDLE + 10]
    mixed = dict(contours)
    index = [frames.index(f) for f in late]
    mixed.update(_contours(cameras, other.mesh, late, centres[index], rotations[index]))
    # neither a steady spin nor a tumble explains two bodies (the tumble from one start)
    config = dataclasses.replace(TangencyConfig(), tumble_spin_steps=0)
    with pytest.raises(
        GeometryError, match=r"steady spin: the tangencies miss a rigid body .*; as a tumble: "
    ):
        reconstruct_by_tangency(mixed, raw, cameras, FPS, G, config, voxels=48)


def test_a_silhouette_merged_with_another_fragment_in_one_view_is_left_out(scene):
    cameras, _, frames, centres, velocity, contours, raw = scene
    shape = rock(np.random.default_rng(3), 4000.0)
    neighbour = rock(np.random.default_rng(9), 1500.0).mesh.copy()
    neighbour.apply_translation([14.0, 3.0, 0.0])  # overlapping the body in the image
    both = trimesh.util.concatenate([shape.mesh, neighbour])
    late = [f for f in frames if f > MIDDLE + 10]
    index = [frames.index(f) for f in late]
    _, rotations = _motion(frames, centres[0], velocity, Rotation.from_rotvec([0.4, 1.1, -0.2]))
    merged = _contours({"cam1": cameras["cam1"]}, both, late, centres[index], rotations[index])
    mixed = {f: {**contours[f], **merged.get(f, {})} for f in frames}
    motion = fit_tangency_motion(mixed, raw, cameras, FPS, G)
    # the merged views go, and no view of the other camera: a wrong pose would spoil both
    left_out = set(motion.excluded)
    assert {camera for _, camera in left_out} == {"cam1"}
    assert len(left_out & {(f, "cam1") for f in late}) >= len(late) - 2
    assert abs(np.linalg.norm(motion.omega_rad_s) / 300.0 - 1.0) < 0.003
    assert np.linalg.norm(motion.velocity_mm_s - velocity) / np.linalg.norm(velocity) < 0.002


def test_bad_input_is_named(scene):
    cameras, _, _, _, _, contours, raw = scene
    with pytest.raises(InputError, match="cameras"):
        fit_tangency_motion(contours, raw, {"cam0": cameras["cam0"]}, FPS, G)
    with pytest.raises(InputError, match="fps"):
        fit_tangency_motion(contours, raw, cameras, 0.0, G)
    few = {f: contours[f] for f in list(contours)[:5]}
    with pytest.raises(GeometryError, match="frames"):
        fit_tangency_motion(few, raw, cameras, FPS, G)
    with pytest.raises(GeometryError, match="frames"):
        fit_tangency_motion(
            contours, raw, cameras, FPS, G, dataclasses.replace(TangencyConfig(), min_frames=99)
        )


@pytest.fixture(scope="module")
def tumbling_scene():
    """A flattened, elongated rock (principal moments ~1 : 1.9 : 2.3) tumbling torque-free
    from 300 rad/s about an axis far from its principal ones: ω swings over the body
    (tens of degrees in the track) while the angular momentum stays put."""
    cameras = {"cam0": asymmetric_cam0(), "cam1": asymmetric_cam1()}
    mesh = rock(np.random.default_rng(5), 4000.0).mesh.copy()
    mesh.apply_transform(np.diag([1.6, 1.0, 0.7, 1.0]))
    mesh.apply_translation(-mesh.center_mass)
    frames = sorted({MIDDLE + s * o for o in OFFSETS for s in (-1, 1)})
    t = (np.asarray(frames) - MIDDLE) / FPS
    start = np.array([3.0, -1.0, 300.0])
    velocity = np.array([-700.0, 400.0, 300.0])
    rotation0 = Rotation.from_rotvec([-0.5, 0.9, 0.3]).as_matrix()
    rotations, omegas = torque_free_motion(OMEGA, mesh.moment_inertia, t, rotation0)
    centres = start + velocity * t[:, None] + 0.5 * G * t[:, None] ** 2
    contours = _contours(cameras, mesh, frames, centres, rotations)
    raw = centres + np.einsum("nij,j->ni", rotations, np.array([0.5, 0.7, -0.4]))
    truth = {"rotations": rotations, "omegas": omegas, "rotation0": rotation0}
    return (
        cameras,
        mesh,
        frames,
        centres,
        velocity,
        contours,
        dict(zip(frames, raw, strict=True)),
        truth,
    )


def test_a_tumble_is_fitted_where_a_steady_spin_misses(tumbling_scene):
    cameras, mesh, _, centres, velocity, contours, raw, truth = tumbling_scene
    swing = np.degrees(
        np.arccos(truth["omegas"] @ OMEGA / 300.0 / np.linalg.norm(truth["omegas"], axis=1))
    )
    assert swing.max() > 20.0  # the scene does tumble
    steady = fit_tangency_motion(contours, raw, cameras, FPS, G)
    config = dataclasses.replace(TangencyConfig(), tumble_spin_steps=0)  # found from one start
    result = reconstruct_by_tangency(contours, raw, cameras, FPS, G, config, voxels=64)
    motion = result.motion
    assert motion.inertia is not None and motion.covariance.shape == (14, 14)
    assert motion.rms_mm < 0.5 * steady.rms_mm
    assert np.linalg.norm(motion.velocity_mm_s - velocity) / np.linalg.norm(velocity) < 0.003
    assert np.max(np.linalg.norm(result.centres_rig_mm - centres, axis=1)) < 0.3
    # the object frame has the rig's axes at the reference frame
    relative = np.einsum("nij,kj->nik", truth["rotations"], truth["rotation0"])
    error = Rotation.from_matrix(np.einsum("nji,njk->nik", result.rig_from_object, relative))
    assert np.degrees(error.magnitude()).max() < 1.0
    mean_rate = float(np.mean(np.linalg.norm(truth["omegas"], axis=1)))
    assert abs(result.spin_rad_s / mean_rate - 1.0) < 0.01
    # the fitted inertia's ratios are the body's (only ratios are observable)
    fitted = np.linalg.eigvalsh(motion.inertia)
    true = np.linalg.eigvalsh(mesh.moment_inertia)
    assert fitted / fitted[0] == pytest.approx(true / true[0], rel=0.1)
    assert 0.98 * mesh.volume < result.mesh.volume < 1.05 * mesh.convex_hull.volume


def test_a_tumble_whose_inertia_the_tangencies_leave_to_the_prior_is_not_believed(
    tumbling_scene,
):
    """Over 5 ms (1.5 rad turned) of contours with 1 px of noise per vertex, the tumble's
    extra parameters are not measured (its ω swings a few degrees): the steady spin is kept,
    its velocity within its uncertainty."""
    cameras, _, frames, _, velocity, contours, raw, _ = tumbling_scene
    near = [f for f in frames if abs(f - MIDDLE) <= 32]
    rng = np.random.default_rng(0)
    noisy = {
        f: {cid: c + rng.normal(0.0, 1.0, c.shape) for cid, c in contours[f].items()} for f in near
    }
    config = dataclasses.replace(TangencyConfig(), tumble_spin_steps=0)  # one tumble start
    result = reconstruct_by_tangency(
        noisy, {f: raw[f] for f in near}, cameras, FPS, G, config, voxels=32
    )
    motion = result.motion
    assert motion.inertia is None and tumble_measured(motion, TangencyConfig()) == 0
    sigma = np.sqrt(np.diag(motion.covariance)[3:6])
    assert np.all(np.abs(motion.velocity_mm_s - velocity) < 3.0 * sigma), (
        motion.velocity_mm_s - velocity,
        sigma,
    )


def test_a_tumble_counts_the_inertia_combinations_its_covariance_measures():
    config = TangencyConfig()
    prior = np.r_[[config.inertia_axes_sigma_rad] * 3, [config.inertia_ratio_sigma] * 2]
    turn = Rotation.from_rotvec([0.3, -0.7, 0.4]).as_matrix()
    basis = np.eye(5)
    basis[:3, :3] = turn  # measured combinations that mix the parameters
    for measured in range(6):
        shares = np.r_[np.full(measured, 0.2), np.full(5 - measured, 0.9)]
        covariance = np.eye(14)
        block = basis @ np.diag(shares**2) @ basis.T
        covariance[9:, 9:] = block * np.outer(prior, prior)
        tumble = SimpleNamespace(inertia=np.eye(3), covariance=covariance)
        assert tumble_measured(tumble, config) == measured
    steady = SimpleNamespace(inertia=None, covariance=np.eye(9))
    assert tumble_measured(steady, config) == 0
    covariance[9, 9] = np.nan
    assert tumble_measured(SimpleNamespace(inertia=np.eye(3), covariance=covariance), config) == 0


def test_a_motion_that_leaves_no_silhouette_to_carve_with_is_a_geometry_error(scene):
    cameras, _, _, _, _, contours, raw = scene
    motion = fit_tangency_motion(contours, raw, cameras, FPS, G)
    everything = tuple((f, cid) for f in contours for cid in cameras)
    carving = (contours, raw, cameras, TangencyConfig(), 32, 8, 0.5)
    with pytest.raises(GeometryError, match="both silhouettes"):
        _carve(dataclasses.replace(motion, excluded=everything), *carving)

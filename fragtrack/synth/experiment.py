"""One synthetic experiment: its plan (rig, fragments, motion, scene) and its frames.

:func:`plan_experiment` draws everything random from one seed (independent streams per
ingredient, so that e.g. a change of texture does not move the fragments).
:func:`render_frame` renders one camera's frame from a plan; frames are independent (the
sensor noise of frame ``f`` of camera ``c`` comes from its own stream), so they can be rendered
in any order or in parallel. Ground-truth tables come from :func:`fragments_table`,
:func:`poses_table` and the projection rows of each rendered frame. Nothing here opens files.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from fragtrack.camera import project
from fragtrack.config import SynthConfig
from fragtrack.errors import InputError
from fragtrack.records import Rig
from fragtrack.schema import GT_FRAGMENTS, GT_POSES, from_records
from fragtrack.synth.effects import BIT_DEPTHS, DustCloud, expose, make_dust
from fragtrack.synth.motion import SCENARIOS, Trajectory, plan_trajectories
from fragtrack.synth.render import CameraView, FragmentModel, ViewRender, render_view
from fragtrack.synth.rig import GRAVITY_RIG_MM_S2, make_rig, working_point
from fragtrack.synth.shading import Backdrop, Light, backdrop_irradiance, default_lights
from fragtrack.synth.shading import make_backdrop as _make_backdrop
from fragtrack.synth.shapes import SHAPE_KINDS, random_shape
from fragtrack.synth.texture import make_texture

BACKDROP_BEHIND_MM = 60.0
"""Distance of each camera's backdrop behind the working point, along its axis."""
BACKDROP_LEVEL = 0.78
"""Full-scale fraction of the backdrop at the image centre (exposure)."""
_STREAMS = ("rig", "shapes", "textures", "motion", "backdrop", "dust", "density")


@dataclass(frozen=True, eq=False)
class ExperimentPlan:
    """Everything needed to render and describe one synthetic experiment.

    Attributes
    ----------
    experiment_id : str
    config : SynthConfig
    seed : int
        The experiment's own seed.
    rig : Rig
    density_g_cm3 : float
    fragments : tuple of FragmentModel
        Ids 1…K.
    trajectories : tuple of Trajectory
    views : dict of str to CameraView
    backdrops : dict of str to Backdrop
    lights : tuple of Light
    gains : dict of str to float
        Full-scale fraction per unit radiance, per camera.
    dust : dict of str to DustCloud
        Per camera (``dust`` scenario only).
    """

    experiment_id: str
    config: SynthConfig
    seed: int
    rig: Rig
    density_g_cm3: float
    fragments: tuple[FragmentModel, ...]
    trajectories: tuple[Trajectory, ...]
    views: dict[str, CameraView]
    backdrops: dict[str, Backdrop]
    lights: tuple[Light, ...]
    gains: dict[str, float]
    dust: dict[str, DustCloud]

    @property
    def frames(self) -> range:
        return range(self.config.frames)

    def time_s(self, frame: int) -> float:
        return frame / self.config.fps

    def poses(self, frame: int) -> list[np.ndarray]:
        """Each fragment's (4, 4) ``rig_from_object`` in ``frame``."""
        return [traj.rig_from_object(self.time_s(frame)) for traj in self.trajectories]


def _check_config(config: SynthConfig) -> None:
    if config.scenario not in SCENARIOS:
        raise InputError(f"is {config.scenario!r}", field="scenario", expected=str(SCENARIOS))
    for name in ("fragments", "frames", "size_px", "background_frames"):
        value = getattr(config, name)
        minimum = 0 if name == "background_frames" else 1
        if int(value) != value or value < minimum:
            raise InputError(f"is {value}", field=name, expected=f"an integer ≥ {minimum}")
    if config.fragments > 65535:
        raise InputError(f"is {config.fragments}", field="fragments", expected="≤ 65535")
    if not config.fps > 0:
        raise InputError(f"is {config.fps}", field="fps", expected="a positive frame rate")
    if config.bit_depth not in BIT_DEPTHS:
        raise InputError(f"is {config.bit_depth}", field="bit_depth", expected=str(BIT_DEPTHS))
    if not 0 <= config.noise_sigma < 0.5:
        raise InputError(f"is {config.noise_sigma}", field="noise_sigma", expected="in [0, 0.5)")
    unknown = sorted(set(config.shape_kinds) - set(SHAPE_KINDS))
    if not config.shape_kinds or unknown:
        raise InputError(
            f"is {config.shape_kinds!r}", field="shape_kinds", expected=f"some of {SHAPE_KINDS}"
        )
    if not config.clean_gap_px >= 0:
        raise InputError(f"is {config.clean_gap_px}", field="clean_gap_px", expected="≥ 0")


def plan_experiment(experiment_id: str, config: SynthConfig, seed: int) -> ExperimentPlan:
    """Draw one experiment.

    Parameters
    ----------
    experiment_id : str
        Its id in the archive.
    config : SynthConfig
        Scenario, sizes, counts and ranges (``config.seed`` is not used here: the archive
        derives each experiment's ``seed`` from it).
    seed : int
        Seed of this experiment; the same seed gives the same experiment.

    Returns
    -------
    ExperimentPlan
    """
    _check_config(config)
    streams = dict(zip(_STREAMS, np.random.SeedSequence(seed).spawn(len(_STREAMS)), strict=True))
    rng = {name: np.random.default_rng(sequence) for name, sequence in streams.items()}
    rig = make_rig(
        rng["rig"],
        cameras=config.cameras,
        size_px=config.size_px,
        pixel_size_mm=config.pixel_size_mm,
        working_distance_mm=config.working_distance_mm,
        field_of_view_mm=config.field_of_view_mm,
    )
    shapes = [
        random_shape(rng["shapes"], config.volume_range_mm3, kinds=config.shape_kinds)
        for _ in range(config.fragments)
    ]
    fragments = tuple(
        FragmentModel(
            fragment_id=index + 1,
            shape=shape,
            texture=make_texture(
                rng["textures"], shape.bounding_radius_mm, mean_albedo=0.35, contrast=0.12
            ),
        )
        for index, shape in enumerate(shapes)
    )
    trajectories = tuple(
        plan_trajectories(
            rng["motion"],
            rig,
            [shape.bounding_radius_mm for shape in shapes],
            scenario=config.scenario,
            duration_s=config.frames / config.fps,
            working_point_mm=working_point(config.working_distance_mm),
            speed_range_m_s=config.speed_range_m_s,
            frames=config.frames,
            hull_vertices_mm=[np.asarray(shape.mesh.vertices) for shape in shapes],
            gap_px=config.clean_gap_px * config.size_px / 1024.0,
            spin_range_rad_s=config.spin_range_rad_s,
            inertias=[np.asarray(shape.mesh.moment_inertia) for shape in shapes],
        )
    )
    low, high = config.density_range_g_cm3
    density = float(rng["density"].uniform(low, high))
    lights = default_lights(rig.cameras)
    views: dict[str, CameraView] = {}
    backdrops: dict[str, Backdrop] = {}
    gains: dict[str, float] = {}
    dust: dict[str, DustCloud] = {}
    target = working_point(config.working_distance_mm)
    for camera in rig.cameras:
        view = CameraView.of(camera)
        views[camera.camera_id] = view
        distance = float(np.linalg.norm(target - camera.center_rig_mm)) + BACKDROP_BEHIND_MM
        directions_rig = view.directions_cam @ camera.rotation_cam_from_rig.astype(np.float32)
        backdrop = _make_backdrop(camera, directions_rig, distance, rng["backdrop"])
        backdrops[camera.camera_id] = backdrop
        ambient, parts = backdrop_irradiance(backdrop, lights)
        centre_radiance = float(np.max(backdrop.albedo)) * (ambient + sum(parts))
        gains[camera.camera_id] = BACKDROP_LEVEL / centre_radiance
        if config.scenario == "dust":
            dust[camera.camera_id] = make_dust(
                rng["dust"],
                camera.height,
                camera.width,
                config.frames,
                tint=0.95 * centre_radiance,
            )
    return ExperimentPlan(
        experiment_id=experiment_id,
        config=config,
        seed=int(seed),
        rig=rig,
        density_g_cm3=density,
        fragments=fragments,
        trajectories=trajectories,
        views=views,
        backdrops=backdrops,
        lights=lights,
        gains=gains,
        dust=dust,
    )


@dataclass(frozen=True, eq=False)
class RenderedFrame:
    """One camera's frame: the recorded image, its instance mask and projection rows."""

    camera_id: str
    frame: int
    image: np.ndarray
    mask: np.ndarray
    projections: list[dict[str, object]]


def _noise_rng(
    plan: ExperimentPlan, camera_index: int, frame: int, kind: int
) -> np.random.Generator:
    return np.random.default_rng([plan.seed, kind, camera_index, frame])


def render_frame(plan: ExperimentPlan, camera_id: str, frame: int) -> RenderedFrame:
    """Render frame ``frame`` of camera ``camera_id``.

    Returns
    -------
    RenderedFrame
        ``image`` in the configured bit depth (uint8, or uint16 for 12 and 16 bit), ``mask``
        (uint16 instance ids at pixel centres) and one :data:`fragtrack.schema.GT_PROJECTIONS`
        row per fragment whose silhouette is in the image.
    """
    if frame not in plan.frames:
        raise InputError(f"is {frame}", field="frame", expected=f"in {plan.frames}")
    view = plan.views.get(camera_id)
    if view is None:
        raise InputError(f"is {camera_id!r}", field="camera_id", expected=str(list(plan.views)))
    poses = plan.poses(frame)
    result = render_view(
        view,
        list(plan.fragments),
        poses,
        backdrop=plan.backdrops[camera_id],
        lights=plan.lights,
        shadows=plan.config.scenario == "shadow",
    )
    radiance = result.radiance
    if camera_id in plan.dust:
        radiance = plan.dust[camera_id].apply(radiance, frame)
    camera_index = plan.rig.camera_ids.index(camera_id)
    image = expose(
        radiance,
        gain=plan.gains[camera_id],
        bit_depth=plan.config.bit_depth,
        noise_sigma=plan.config.noise_sigma,
        rng=_noise_rng(plan, camera_index, frame, 0),
    )
    rows = _projection_rows(plan, view, frame, poses, result)
    return RenderedFrame(camera_id, frame, image, result.mask, rows)


def _projection_rows(
    plan: ExperimentPlan,
    view: CameraView,
    frame: int,
    poses: list[np.ndarray],
    result: ViewRender,
) -> list[dict[str, object]]:
    rows = []
    for fid in sorted(fid for fid, area in result.full_area_px.items() if area > 0):
        u0, v0, u1, v1 = result.boxes[fid]
        vv, uu = np.nonzero(result.mask[v0 : v1 + 1, u0 : u1 + 1] == fid)
        com_uv = project(view.camera, poses[fid - 1][:3, 3][None, :])[0]
        visible = len(uu) > 0
        rows.append(
            {
                "experiment_id": plan.experiment_id,
                "fragment_id": fid,
                "camera_id": view.camera.camera_id,
                "frame": frame,
                "area_px": float(len(uu)),
                "full_area_px": float(result.full_area_px[fid]),
                "u_px": float(uu.mean() + u0) if visible else np.nan,
                "v_px": float(vv.mean() + v0) if visible else np.nan,
                "u_com_px": float(com_uv[0]),
                "v_com_px": float(com_uv[1]),
                "bbox_u0": int(uu.min() + u0) if visible else -1,
                "bbox_v0": int(vv.min() + v0) if visible else -1,
                "bbox_u1": int(uu.max() + u0) if visible else -1,
                "bbox_v1": int(vv.max() + v0) if visible else -1,
                "truncated": result.truncated[fid],
            }
        )
    return rows


def render_background(plan: ExperimentPlan, camera_id: str, index: int) -> np.ndarray:
    """Background frame ``index`` of camera ``camera_id``: the empty, lit scene with noise."""
    view = plan.views[camera_id]
    result = render_view(
        view, [], [], backdrop=plan.backdrops[camera_id], lights=plan.lights, shadows=False
    )
    camera_index = plan.rig.camera_ids.index(camera_id)
    return expose(
        result.radiance,
        gain=plan.gains[camera_id],
        bit_depth=plan.config.bit_depth,
        noise_sigma=plan.config.noise_sigma,
        rng=_noise_rng(plan, camera_index, index, 1),
    )


def fragments_table(plan: ExperimentPlan, mesh_files: list[str]) -> pd.DataFrame:
    """The :data:`fragtrack.schema.GT_FRAGMENTS` table of the plan's fragments."""
    times = np.arange(plan.config.frames) / plan.config.fps
    rows = []
    for model, trajectory, mesh_file in zip(
        plan.fragments, plan.trajectories, mesh_files, strict=True
    ):
        shape = model.shape
        rows.append(
            {
                "experiment_id": plan.experiment_id,
                "fragment_id": model.fragment_id,
                "shape_kind": shape.kind,
                "volume_mm3": shape.volume_mm3,
                "surface_area_mm2": shape.surface_area_mm2,
                "density_g_cm3": plan.density_g_cm3,
                "mass_g": plan.density_g_cm3 * shape.volume_mm3 / 1000.0,
                "equivalent_diameter_mm": shape.equivalent_diameter_mm,
                "spin_rad_s": float(np.mean(np.linalg.norm(trajectory.omegas(times), axis=1))),
                "mesh_file": mesh_file,
            }
        )
    return from_records(rows, GT_FRAGMENTS)


def _quaternion(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w ≥ 0, of a (3, 3) rotation (Shepperd's method)."""
    m = rotation
    trace = np.trace(m)
    if trace > 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = np.array(
            [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
        )
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = np.empty(4)
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def poses_table(plan: ExperimentPlan) -> pd.DataFrame:
    """The :data:`fragtrack.schema.GT_POSES` table: every fragment in every frame."""
    frames = np.arange(plan.config.frames)
    times = frames / plan.config.fps
    rows = []
    for model, trajectory in zip(plan.fragments, plan.trajectories, strict=True):
        positions = trajectory.position(times)
        velocities = trajectory.velocity(times)
        rotations = trajectory.rotations(times)
        for frame, t, position, velocity, rotation in zip(
            frames, times, positions, velocities, rotations, strict=True
        ):
            qw, qx, qy, qz = _quaternion(rotation)
            rows.append(
                {
                    "experiment_id": plan.experiment_id,
                    "fragment_id": model.fragment_id,
                    "frame": int(frame),
                    "t_s": float(t),
                    "tx_mm": position[0],
                    "ty_mm": position[1],
                    "tz_mm": position[2],
                    "qw": qw,
                    "qx": qx,
                    "qy": qy,
                    "qz": qz,
                    "vx_mm_s": velocity[0],
                    "vy_mm_s": velocity[1],
                    "vz_mm_s": velocity[2],
                }
            )
    return from_records(rows, GT_POSES)


def scene_description(plan: ExperimentPlan) -> dict[str, object]:
    """Plain description of the generator's choices (for ``ground_truth/scene.yaml``)."""
    config = plan.config
    return {
        "generator": "fragtrack.synth",
        "seed": plan.seed,
        "scenario": config.scenario,
        "frames": config.frames,
        "fps": config.fps,
        "bit_depth": config.bit_depth,
        "noise_sigma": config.noise_sigma,
        "gravity_rig_mm_s2": [float(v) for v in GRAVITY_RIG_MM_S2],
        "working_point_mm": [float(v) for v in working_point(config.working_distance_mm)],
        "lights": [
            {"direction_rig": [float(v) for v in light.direction_rig], "intensity": light.intensity}
            for light in plan.lights
        ],
        "backdrops": {
            camera_id: {
                "point_mm": [float(v) for v in backdrop.point_mm],
                "normal": [float(v) for v in backdrop.normal],
            }
            for camera_id, backdrop in plan.backdrops.items()
        },
        "shadows": config.scenario == "shadow",
        "dust": bool(plan.dust),
    }

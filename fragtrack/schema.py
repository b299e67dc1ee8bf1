"""The column contract of every table that stages hand over or write as Parquet.

A table is a pandas DataFrame with exactly the columns of its :class:`TableSchema`, in that
order, with those dtypes. :func:`conform` checks a frame and casts it; :func:`empty` makes an
empty frame with the right columns. The schema version goes into every Parquet file's metadata
(see :mod:`fragtrack.io.tables`); bump it when a column changes meaning.
"""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from fragtrack.errors import SchemaError

SCHEMA_VERSION = 1


@dataclass(frozen=True)
class Column:
    """One column: its name (with the unit in it), its dtype and what it holds."""

    name: str
    dtype: str
    description: str = ""


@dataclass(frozen=True)
class TableSchema:
    """The columns of one table, in order."""

    name: str
    columns: tuple[Column, ...]
    version: int = SCHEMA_VERSION

    @property
    def names(self) -> list[str]:
        return [column.name for column in self.columns]

    @property
    def dtypes(self) -> dict[str, str]:
        return {column.name: column.dtype for column in self.columns}


def empty(schema: TableSchema) -> pd.DataFrame:
    """An empty DataFrame with the columns and dtypes of ``schema``."""
    return pd.DataFrame({c.name: pd.Series(dtype=_pandas_dtype(c.dtype)) for c in schema.columns})


def _pandas_dtype(dtype: str) -> object:
    return object if dtype == "object" else ("str" if dtype == "string" else dtype)


def conform(frame: pd.DataFrame, schema: TableSchema, *, source: str = "") -> pd.DataFrame:
    """Check that ``frame`` has the columns of ``schema``; return it cast and in column order.

    Raises
    ------
    SchemaError
        If a column is missing or extra, or cannot be cast to its dtype. The message names the
        table, the column and ``source`` (a file or stage) when given.
    """
    where = source or f"table '{schema.name}'"
    missing = [name for name in schema.names if name not in frame.columns]
    if missing:
        raise SchemaError(
            f"missing columns {missing}", path=where, expected=f"columns {schema.names}"
        )
    extra = [name for name in frame.columns if name not in schema.names]
    if extra:
        raise SchemaError(f"unexpected columns {extra}", path=where, expected=str(schema.names))
    out = frame.loc[:, schema.names].copy()
    for column in schema.columns:
        if column.dtype in ("object",):
            continue
        try:
            if column.dtype == "string":
                out[column.name] = out[column.name].astype("str")
            elif column.dtype.startswith("int") and out[column.name].isna().any():
                raise ValueError("holds missing values")
            else:
                out[column.name] = out[column.name].astype(column.dtype)
        except (TypeError, ValueError) as exc:
            raise SchemaError(
                f"cannot be read as {column.dtype}: {exc}", path=where, field=column.name
            ) from exc
    return out.reset_index(drop=True)


def from_records(records: list[dict[str, object]], schema: TableSchema) -> pd.DataFrame:
    """A conformed DataFrame from a list of row mappings (an empty list gives an empty table)."""
    if not records:
        return empty(schema)
    return conform(pd.DataFrame.from_records(records), schema)


def _columns(*specs: tuple[str, str, str]) -> tuple[Column, ...]:
    return tuple(Column(name, dtype, description) for name, dtype, description in specs)


GT_FRAGMENTS = TableSchema(
    "gt_fragments",
    _columns(
        ("experiment_id", "string", "experiment identifier"),
        ("fragment_id", "int64", "true fragment identifier (1-based)"),
        ("shape_kind", "string", "voronoi_cell | rock | sphere | box"),
        ("volume_mm3", "float64", "exact volume of the closed mesh"),
        ("surface_area_mm2", "float64", "surface area of the mesh"),
        ("density_g_cm3", "float64", "material density"),
        ("mass_g", "float64", "density × volume"),
        ("equivalent_diameter_mm", "float64", "diameter of the sphere of equal volume"),
        ("spin_rad_s", "float64", "mean magnitude of the angular velocity over the recording"),
        ("mesh_file", "string", "mesh in the object frame, relative to ground_truth/"),
    ),
)

GT_POSES = TableSchema(
    "gt_poses",
    _columns(
        ("experiment_id", "string", "experiment identifier"),
        ("fragment_id", "int64", "true fragment identifier"),
        ("frame", "int64", "frame number"),
        ("t_s", "float64", "frame / fps"),
        ("tx_mm", "float64", "rig_from_object translation = centre of mass in the rig frame"),
        ("ty_mm", "float64", ""),
        ("tz_mm", "float64", ""),
        ("qw", "float64", "rig_from_object rotation as a unit quaternion (w, x, y, z)"),
        ("qx", "float64", ""),
        ("qy", "float64", ""),
        ("qz", "float64", ""),
        ("vx_mm_s", "float64", "true velocity of the centre of mass in the rig frame"),
        ("vy_mm_s", "float64", ""),
        ("vz_mm_s", "float64", ""),
    ),
)

SFM_POSES = TableSchema(
    "sfm_poses",
    _columns(
        ("experiment_id", "string", "experiment identifier"),
        ("track_id", "int64", "the fragment's track"),
        ("camera_id", "string", "the camera whose images SfM registered"),
        ("frame", "int64", "registered frame"),
        ("tx_mm", "float64", "rig_from_object translation = centre of mass in the rig frame"),
        ("ty_mm", "float64", "as tx_mm"),
        ("tz_mm", "float64", "as tx_mm"),
        (
            "qw",
            "float64",
            "rig_from_object rotation as a unit quaternion (w, x, y, z); object = the mesh's "
            "frame (meshes/<track_id>.glb, rig frame, mm)",
        ),
        ("qx", "float64", "as qw"),
        ("qy", "float64", "as qw"),
        ("qz", "float64", "as qw"),
    ),
)

GT_PROJECTIONS = TableSchema(
    "gt_projections",
    _columns(
        ("experiment_id", "string", "experiment identifier"),
        ("fragment_id", "int64", "true fragment identifier"),
        ("camera_id", "string", "camera identifier"),
        ("frame", "int64", "frame number"),
        ("area_px", "float64", "visible (unoccluded) mask area in pixels"),
        ("full_area_px", "float64", "silhouette area ignoring occlusion by other fragments"),
        ("u_px", "float64", "centroid of the visible mask"),
        ("v_px", "float64", ""),
        ("u_com_px", "float64", "projection of the true centre of mass"),
        ("v_com_px", "float64", ""),
        ("bbox_u0", "int64", "box of the visible mask, inclusive"),
        ("bbox_v0", "int64", ""),
        ("bbox_u1", "int64", ""),
        ("bbox_v1", "int64", ""),
        ("truncated", "bool", "the silhouette touches the image border"),
    ),
)

DETECTIONS = TableSchema(
    "detections",
    _columns(
        ("experiment_id", "string", "experiment identifier"),
        ("camera_id", "string", "camera identifier"),
        ("frame", "int64", "frame number"),
        ("t_s", "float64", "frame / fps"),
        ("detection_id", "int64", "0-based index within (camera_id, frame): the key is all three"),
        ("u_px", "float64", "coverage-weighted centroid (distorted pixels, OpenCV)"),
        ("v_px", "float64", ""),
        ("area_px", "float64", "sub-pixel area: sum of the coverage estimate"),
        ("pixel_count", "int64", "pixels of the thresholded connected component"),
        ("bbox_u0", "int64", "box of the thresholded component, inclusive"),
        ("bbox_v0", "int64", ""),
        ("bbox_u1", "int64", ""),
        ("bbox_v1", "int64", ""),
        ("mean_intensity", "float64", "mean recorded value over the component (DN)"),
        ("contrast", "float64", "mean frame − background over the component (DN; < 0 darker)"),
        ("touches_border", "bool", "the component touches the image border"),
        ("method", "string", "background | maskrcnn"),
        (
            "score",
            "float64",
            "detection confidence: |contrast| / noise sigma for 'background', the network's "
            "instance score (0–1) for 'maskrcnn'",
        ),
        (
            "contour_uv_px",
            "object",
            "outer sub-pixel contour, closed, flattened [u0, v0, u1, v1, ...] (list<double>)",
        ),
    ),
)

MATCHES = TableSchema(
    "matches",
    _columns(
        ("experiment_id", "string", "experiment identifier"),
        ("frame", "int64", "frame number"),
        ("t_s", "float64", "frame / fps"),
        ("camera_id_a", "string", "first camera of the pair"),
        ("detection_id_a", "int64", "detection in camera a; -1 when seen by camera b only"),
        ("camera_id_b", "string", "second camera of the pair"),
        ("detection_id_b", "int64", "detection in camera b; -1 when seen by camera a only"),
        ("u_a_px", "float64", "centroid in camera a to triangulate (distorted px); NaN if none"),
        ("v_a_px", "float64", ""),
        ("u_b_px", "float64", "centroid in camera b to triangulate; for a 'split' row the part"),
        ("v_b_px", "float64", "of the merged blob inside the other view's epipolar band"),
        ("epipolar_distance_px", "float64", "symmetric: mean of the two distances below"),
        ("epipolar_distance_a_px", "float64", "centroid a to the epipolar line of b (undist.)"),
        ("epipolar_distance_b_px", "float64", "centroid b to the epipolar line of a (undist.)"),
        ("extent_iou", "float64", "overlap of the two views' pencils of epipolar planes"),
        ("cost", "float64", "assignment cost; NaN for one-view rows"),
        ("n_candidates", "int64", "candidates inside the gate for this row's detection(s)"),
        ("status", "string", "matched | ambiguous | split | single_view | border"),
        ("ambiguous", "bool", "another candidate inside the gate had a similar cost"),
        ("unequal_counts", "bool", "the two cameras have different detection counts this frame"),
    ),
)

POINTS = TableSchema(
    "points",
    _columns(
        ("experiment_id", "string", "experiment identifier"),
        ("frame", "int64", "frame number"),
        ("t_s", "float64", "frame / fps"),
        ("camera_id_a", "string", "first camera of the pair"),
        ("detection_id_a", "int64", "detection in camera a"),
        ("camera_id_b", "string", "second camera of the pair"),
        ("detection_id_b", "int64", "detection in camera b"),
        ("x_mm", "float64", "midpoint of the two rays' common perpendicular, rig frame"),
        ("y_mm", "float64", ""),
        ("z_mm", "float64", ""),
        ("ray_distance_mm", "float64", "length of the common perpendicular (ray residual)"),
        ("reprojection_a_px", "float64", "|project(point) − centroid| in camera a"),
        ("reprojection_b_px", "float64", "|project(point) − centroid| in camera b"),
        ("ray_angle_deg", "float64", "angle between the two rays"),
        ("match_status", "string", "status of the match row (matched | ambiguous | split)"),
        ("status", "string", "ok | parallel_rays | behind_camera"),
    ),
)

TRACKS = TableSchema(
    "tracks",
    _columns(
        ("experiment_id", "string", "experiment identifier"),
        ("track_id", "int64", "fragment id: 1-based, in order of track confirmation"),
        ("frame", "int64", "frame number"),
        ("t_s", "float64", "frame / fps"),
        ("status", "string", "measured | coasted (predicted, no point) | weak (merged blob point)"),
        ("detection_id_a", "int64", "detection in camera a of the assigned point; -1 coasted"),
        ("detection_id_b", "int64", "detection in camera b of the assigned point; -1 coasted"),
        ("x_raw_mm", "float64", "triangulated point assigned to the track; NaN when coasted"),
        ("y_raw_mm", "float64", ""),
        ("z_raw_mm", "float64", ""),
        (
            "x_centre_mm",
            "float64",
            "centre of mass the motion columns are smoothed from: the raw point, or with a hull "
            "the raw point less the hull's silhouette-centroid bias (fragtrack.tracking.centre)",
        ),
        ("y_centre_mm", "float64", ""),
        ("z_centre_mm", "float64", ""),
        (
            "centre_source",
            "string",
            "silhouette (x_centre = x_raw) | hull (bias removed) | frontier (registered) | "
            "sfm (a rotating fragment's carved-mesh centre from its SfM poses) | tangency (a "
            "turning fragment's centre of mass from its free flight fitted to both cameras' "
            "epipolar tangencies)",
        ),
        ("x_mm", "float64", "Kalman-filtered position (causal), rig frame"),
        ("y_mm", "float64", ""),
        ("z_mm", "float64", ""),
        ("vx_mm_s", "float64", "Kalman-filtered velocity"),
        ("vy_mm_s", "float64", ""),
        ("vz_mm_s", "float64", ""),
        ("position_sigma_mm", "float64", "sqrt(trace(P_position) / 3)"),
        ("velocity_sigma_mm_s", "float64", "sqrt(trace(P_velocity) / 3)"),
        ("x_smooth_mm", "float64", "smoothed position (fragtrack.tracking.motion; NaN until then)"),
        ("y_smooth_mm", "float64", ""),
        ("z_smooth_mm", "float64", ""),
        ("vx_smooth_mm_s", "float64", "smoothed velocity"),
        ("vy_smooth_mm_s", "float64", ""),
        ("vz_smooth_mm_s", "float64", ""),
        ("ax_smooth_mm_s2", "float64", "smoothed acceleration"),
        ("ay_smooth_mm_s2", "float64", ""),
        ("az_smooth_mm_s2", "float64", ""),
        (
            "vx_flight_mm_s",
            "float64",
            "velocity of the free-flight fit of the whole track (fragtrack.tracking.free_flight: "
            "parabola under gravity, spin-periodic wobble modelled); NaN without a fit",
        ),
        ("vy_flight_mm_s", "float64", ""),
        ("vz_flight_mm_s", "float64", ""),
    ),
    version=3,  # 2: the centre columns came in; 3: the free-flight velocity
)

FRAGMENTS = TableSchema(
    "fragments",
    _columns(
        ("experiment_id", "string", "experiment identifier"),
        ("track_id", "int64", "fragment id (= track id)"),
        ("status", "string", "ok | single_view | degenerate | no_frames | failed"),
        ("error", "string", "why the status is not ok (empty when ok)"),
        (
            "method",
            "string",
            "cones (viewing cones, perspective) | parallel (paper's extrusion) | sfm (rotating: "
            "SfM poses from one camera, both cameras' silhouettes carved) | tangency (rotating: "
            "poses from both cameras' epipolar tangencies, silhouettes carved)",
        ),
        (
            "frames_used",
            "int64",
            "frames whose hulls were intersected (sfm: registered; tangency: frames with a pose)",
        ),
        ("reference_frame", "int64", "frame of the reference position; -1 without hull"),
        ("volume_bound_mm3", "float64", "two-view hull volume: an upper bound"),
        ("volume_bound_lo_mm3", "float64", "hull volume with contours eroded by the pixel band"),
        ("volume_bound_hi_mm3", "float64", "hull volume with contours dilated: the bound"),
        ("volume_mm3", "float64", "corrected estimate: shape prior's median ratio × hull"),
        ("volume_lo_mm3", "float64", "90 % interval of the estimate, lower end"),
        ("volume_hi_mm3", "float64", "90 % interval of the estimate, upper end"),
        ("density_g_cm3", "float64", "material density used for the mass"),
        ("mass_g", "float64", "density × volume_mm3"),
        ("mass_lo_g", "float64", "density × volume_lo_mm3"),
        ("mass_hi_g", "float64", "density × volume_hi_mm3"),
        (
            "volume_sigma_mm3",
            "float64",
            "standard uncertainty of volume_mm3: the 90 % interval's width / (2 × 1.645) "
            "(fragtrack.shape.uncertainty)",
        ),
        ("mass_sigma_g", "float64", "standard uncertainty of mass_g (density exact)"),
        ("surface_area_mm2", "float64", "surface area of the hull mesh"),
        ("length_mm", "float64", "hull extents along its principal axes of inertia, longest"),
        ("width_mm", "float64", ""),
        ("thickness_mm", "float64", ""),
        ("equivalent_diameter_mm", "float64", "diameter of the sphere of volume volume_mm3"),
        ("sphericity", "float64", "pi^(1/3) (6V)^(2/3) / A of the hull mesh"),
        ("prior_version", "int64", "version of the shape prior (fragtrack/data)"),
        ("prior_extrapolated", "bool", "a hull feature lay outside the prior's calibration"),
        (
            "speed_mm_s",
            "float64",
            "mean speed over the track: of the free-flight fit, else of the smoothed velocity",
        ),
        ("kinetic_energy_j", "float64", "½ mass_g speed² in J"),
        ("launch_t_s", "float64", "time of the track's first measured frame: launch values"),
        ("vx_launch_mm_s", "float64", "free-flight velocity at launch_t_s, rig frame"),
        ("vy_launch_mm_s", "float64", ""),
        ("vz_launch_mm_s", "float64", ""),
        ("vx_launch_sigma_mm_s", "float64", "standard uncertainty (HAC) of vx_launch_mm_s"),
        ("vy_launch_sigma_mm_s", "float64", ""),
        ("vz_launch_sigma_mm_s", "float64", ""),
        ("speed_launch_mm_s", "float64", "|v| at launch_t_s"),
        ("speed_launch_sigma_mm_s", "float64", "standard uncertainty of speed_launch_mm_s"),
        ("kinetic_energy_launch_j", "float64", "½ mass_g speed_launch_mm_s² in J"),
        (
            "kinetic_energy_launch_sigma_j",
            "float64",
            "standard uncertainty of kinetic_energy_launch_j, from mass_sigma_g and "
            "speed_launch_sigma_mm_s (first order)",
        ),
        (
            "wobble_rad_s",
            "float64",
            "angular frequency of the centre's spin-periodic wobble in the fit (NaN: none kept)",
        ),
        ("flight_residual_mm", "float64", "RMS of the centres about the free-flight fit"),
        ("mesh_file", "string", "meshes/<track_id>.glb (metres); empty without hull"),
        (
            "spin_source",
            "string",
            "where the spin comes from: sfm (orientations), tangency (the free-flight fit of a "
            "steady spin to the epipolar tangencies), tumble (that of a torque-free tumble), "
            "silhouettes (their period), or empty",
        ),
        (
            "spin_rad_s",
            "float64",
            "rate of the angular velocity, a tumble's mean over the track (NaN: not measured, "
            "e.g. not turning)",
        ),
        ("spin_sigma_rad_s", "float64", "standard uncertainty of spin_rad_s"),
        (
            "spin_axis_x",
            "float64",
            "unit vector of the spin axis, rig frame, right-handed turn (sfm and tangency; a "
            "tumble's angular momentum)",
        ),
        ("spin_axis_y", "float64", "as spin_axis_x"),
        ("spin_axis_z", "float64", "as spin_axis_x"),
        (
            "spin_axis_sigma_deg",
            "float64",
            "standard uncertainty of the spin axis: RMS angle between fitted and true axis",
        ),
        (
            "rotation_note",
            "string",
            "why a fragment found turning has no poses: each method tried and its reason "
            "('; '-separated), so it got the smallest hull of one instant; empty otherwise",
        ),
    ),
    version=6,  # 2: spin_rad_s, the sfm method; 3: the free-flight launch; 4: uncertainties;
    # 5: the spin's axis and uncertainties; 6: rotation_note
)

ALL_SCHEMAS: dict[str, TableSchema] = {
    schema.name: schema
    for schema in (
        GT_FRAGMENTS,
        GT_POSES,
        GT_PROJECTIONS,
        DETECTIONS,
        MATCHES,
        POINTS,
        TRACKS,
        FRAGMENTS,
    )
}

"""The dashboard's fragments table comes from the schema: every FRAGMENTS column but the
constant ones, in order, headers with units, numbers to four significant digits."""

from __future__ import annotations

import math

import numpy as np

from fragtrack.schema import FRAGMENTS, from_records
from fragtrack.shape.reconstruct import failed_row
from tasks.artifacts import DASHBOARD_LEFT_OUT, fragments_table, header, rounded


def test_headers_carry_units():
    assert header("volume_lo_mm3") == "volume lo (mm³)"
    assert header("speed_launch_sigma_mm_s") == "speed launch sigma (mm/s)"
    assert header("density_g_cm3") == "density (g/cm³)"
    assert header("kinetic_energy_j") == "kinetic energy (J)"
    assert header("status") == "status"


def test_numbers_are_rounded_to_meaningful_digits():
    assert rounded(1234.5678) == 1235.0
    assert rounded(0.000123456) == 0.0001235
    assert rounded(-98765.4321) == -98770.0
    assert rounded(0.0) == 0.0 and rounded(7) == 7 and rounded("x") == "x"


def test_every_schema_column_is_in_the_table_with_its_interval():
    row = failed_row("exp-1", 3, 2.65, "GeometryError: no hull", "cones")
    row.update(volume_mm3=1234.5678, volume_lo_mm3=1000.004, volume_hi_mm3=1500.0)
    (shown,) = fragments_table(from_records([row], FRAGMENTS))
    expected = [header(c.name) for c in FRAGMENTS.columns if c.name not in DASHBOARD_LEFT_OUT]
    assert list(shown) == expected
    assert shown["volume (mm³)"] == 1235.0 and shown["volume lo (mm³)"] == 1000.0
    assert shown["volume hi (mm³)"] == 1500.0 and shown["status"] == "failed"
    assert shown["mass (g)"] is None  # NaN is an empty cell, not "nan"
    assert not any(isinstance(v, float) and math.isnan(v) for v in shown.values())
    assert np.isfinite(shown["density (g/cm³)"])

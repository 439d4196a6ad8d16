"""Table II: a speed filter with the true load is blind to Model A, the parity is not."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from rover_hil.table2 import RATIOS, Table2Result, Table2Row, reproduce

# Every test shares one reproduction of about 2 s.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def table(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Table2Result]:
    out = tmp_path_factory.mktemp("table2")
    return out, reproduce(out, plots=True)


def _row(result: Table2Result, model: str, ratio: float) -> Table2Row:
    return next(r for r in result.rows if r.model == model and r.ratio == ratio)


def test_files_written(table: tuple[Path, Table2Result]) -> None:
    out, _ = table
    for name in ("table2.md", "table2.csv", "table2.png", "table2_residuals.png"):
        assert (out / name).stat().st_size > 0
    with (out / "table2.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 * len(RATIOS)
    assert "absolute numbers differ" in (out / "table2.md").read_text()


def test_paper_style_residual_of_model_a_is_far_below_model_b(
        table: tuple[Path, Table2Result]) -> None:
    _, result = table
    for ratio in RATIOS:
        a, b = _row(result, "A", ratio), _row(result, "B", ratio)
        # With its mechanical model exact the filter is blind to A: orders of magnitude.
        assert a.known_load_rad_s < 0.01 * b.known_load_rad_s
        # On telemetry (nominal load) A still shows less than B.
        assert a.nominal_load_rad_s < b.nominal_load_rad_s


def test_model_b_residual_grows_with_delta(table: tuple[Path, Table2Result]) -> None:
    _, result = table
    b = [_row(result, "B", r).known_load_rad_s for r in RATIOS]
    assert all(x < y for x, y in zip(b, b[1:]))


def test_detector_residual_sees_model_a(table: tuple[Path, Table2Result]) -> None:
    _, result = table
    a = [_row(result, "A", r) for r in RATIOS]
    shifts = [abs(r.detector_residual_v) for r in a]
    assert all(x < y for x, y in zip(shifts, shifts[1:]))
    assert all(r.detector_residual_v < 0 for r in a)  # a short lowers V - R I - Ke w
    assert a[0].detector_sigmas > 4.0
    # The noise-free parity shift is about -delta R0 I.
    assert a[0].parity_shift_v == pytest.approx(-0.1 * 4.0 * a[0].current_a, rel=0.25)

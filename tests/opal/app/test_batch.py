"""opal batch on a 2-worker Dask LocalCluster on loopback: sweeps, synth tasks, failures, re-runs."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest

from opal.app.batch import parse_sweeps, parse_synth, sweep_points, task_key
from opal.app.cli import main
from opal.status import InputError


def test_sweeps_make_every_combination():
    sweeps = parse_sweeps(["tracking.confirm_hits=2,3", "stereo.mode=SGBM,SGBM_3WAY"])
    assert sweeps == [("tracking.confirm_hits", ["2", "3"]), ("stereo.mode", ["SGBM", "SGBM_3WAY"])]
    assert sweep_points(sweeps) == [
        ("tracking.confirm_hits=2", "stereo.mode=SGBM"),
        ("tracking.confirm_hits=2", "stereo.mode=SGBM_3WAY"),
        ("tracking.confirm_hits=3", "stereo.mode=SGBM"),
        ("tracking.confirm_hits=3", "stereo.mode=SGBM_3WAY"),
    ]
    assert sweep_points([]) == [()]
    assert parse_synth(["rock_field:0-2", "pass_rock:5,7"]) == [
        ("rock_field", 0),
        ("rock_field", 1),
        ("rock_field", 2),
        ("pass_rock", 5),
        ("pass_rock", 7),
    ]


@pytest.mark.parametrize(
    "sweep, message", [("confirm_hits=2", "expected section.key"), ("a.b=", "expected"), ("a.b", "expected")]
)
def test_bad_sweeps_are_clear_errors(sweep, message):
    with pytest.raises(InputError, match=message):
        parse_sweeps([sweep])


def test_bad_synth_specs_are_clear_errors():
    with pytest.raises(InputError, match="no scenario"):
        parse_synth(["moon_base:0"])
    with pytest.raises(InputError, match="seeds must be"):
        parse_synth(["rock_field:a-b"])


def test_results_are_keyed_by_clip_parameters_and_code():
    base = task_key("clip", ("a.b=1",), "v1", "")
    assert base == task_key("clip", ("a.b=1",), "v1", "")
    assert (
        len(
            {
                base,
                task_key("clip2", ("a.b=1",), "v1", ""),
                task_key("clip", ("a.b=2",), "v1", ""),
                task_key("clip", ("a.b=1",), "v2", ""),
                task_key("clip", ("a.b=1",), "v1", "stereo: {}"),
            }
        )
        == 5
    )


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.mark.slow
def test_a_batch_runs_on_a_local_cluster_reports_failures_and_skips_finished_tasks(
    rendered_clip, tmp_path: Path, capsys
):
    good = rendered_clip("walkable_only", (), 5)
    broken = tmp_path / "broken"
    shutil.copytree(good, broken)
    (broken / "truth.json").write_text('{"format": "opal-truth/1", "rocks": [{"id": "x"}]}')
    out = tmp_path / "batch"
    args = [
        "batch",
        str(good),
        str(broken),
        "--synth",
        "two_rocks_in_line:3",
        "--synth-frames",
        "5",
        "--sweep",
        "tracking.confirm_hits=2,3",
        "--out",
        str(out),
        "--workers",
        "2",
        "--quiet",
    ]
    assert main(args) == 1  # a task failed
    printed = capsys.readouterr().out
    assert "6 tasks (0 already done)" in printed
    assert f"FAILED {broken} tracking.confirm_hits=2" in printed and "rocks[0].id" in printed
    rows = _rows(out / "results.csv")
    assert len(rows) == 6
    by_clip = {(Path(r["clip"]).name, r["tracking.confirm_hits"]): r for r in rows}
    assert len(by_clip) == 6
    assert all(by_clip[(Path(good).name, h)]["status"] == "ok" for h in ("2", "3"))
    assert all(by_clip[("broken", h)]["status"] == "failed" for h in ("2", "3"))
    assert all(by_clip[("two_rocks_in_line-s3-5f", h)]["status"] == "ok" for h in ("2", "3"))
    assert by_clip[(Path(good).name, "2")]["precision"] == "1.0000"  # nothing to find, nothing reported
    assert (out / "clips" / "two_rocks_in_line-s3-5f" / "truth.json").is_file()
    assert (out / "plot_tracking_confirm_hits.png").stat().st_size > 20_000
    # again: the finished tasks are skipped, the failed ones are tried again
    assert main(args) == 1
    assert "6 tasks (4 already done)" in capsys.readouterr().out

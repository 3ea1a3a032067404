"""``fancy123-eval closure`` on run directories written by the evaluation's own writer, checked
against a hand computation, and on the committed runs in ``docs/results/``."""
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fancy123.eval.analysis import AnalysisError, StageRef, closure_analysis, gap_closure
from fancy123.eval.runner import summarise, write_outputs

RESULTS = Path(__file__).resolve().parents[2] / "docs" / "results"


def _row(obj, stage, psnr, mvd=None, ssim=0.9, lpips=0.1):
    row = {"object": obj, "stage": stage, "psnr": psnr, "ssim": ssim, "lpips": lpips, "seconds": 1.0, "faces": 100}
    if mvd is not None:
        row["mv_disagreement"] = mvd
    return row


def _write_run(run: Path, rows: list[dict]) -> Path:
    run.mkdir(parents=True)
    write_outputs(run, rows, summarise(rows, len({r["object"] for r in rows})), [])
    return run


@pytest.fixture
def runs(tmp_path):
    """An oracle run (one stage) and a warped run (backbone, unproject, appearance) of two
    objects, plus a third object that only the warped run has."""
    oracle = _write_run(tmp_path / "oracle", [_row("a", "backbone", 20.0), _row("a", "unproject", 30.0, 0.01),
                                              _row("b", "backbone", 20.0), _row("b", "unproject", 34.0, 0.03)])
    warped = _write_run(tmp_path / "warped", [
        _row("a", "backbone", 27.0, ssim=0.95, lpips=0.09), _row("a", "unproject", 26.0, 0.05, lpips=0.08),
        _row("a", "appearance", 29.0, 0.02, ssim=0.92, lpips=0.07),
        _row("b", "backbone", 31.0), _row("b", "unproject", 30.0, 0.07), _row("b", "appearance", 29.0, 0.08),
        _row("c", "backbone", 1.0), _row("c", "unproject", 2.0, 0.5), _row("c", "appearance", 3.0, 0.4)])
    return oracle, warped


def test_closures_match_a_hand_computation(runs):
    oracle, warped = runs
    out = closure_analysis(StageRef(oracle, "unproject"), StageRef(warped, "unproject"), StageRef(warped, "appearance"))
    # object c is not in the oracle run: left out of every mean
    assert out["objects"] == 2 and out["left_out"] == ["c"]
    # means over a, b: D_a = 0.02, D_b = 0.06, D_c = 0.05; P_a = 32, P_b = 28, P_c = 29
    assert out["consistency_closure"] == pytest.approx((0.06 - 0.05) / (0.06 - 0.02))
    assert out["psnr_closure"] == pytest.approx((29 - 28) / (32 - 28))
    # per object: a closes (0.05-0.02)/(0.05-0.01) = 0.75 and (29-26)/(30-26) = 0.75;
    # b gets worse than ghosting: (0.07-0.08)/(0.07-0.03) = -0.25, (29-30)/(34-30) = -0.25
    assert out["per_object"]["a"] == pytest.approx({"consistency": 0.75, "psnr": 0.75})
    assert out["per_object"]["b"] == pytest.approx({"consistency": -0.25, "psnr": -0.25})
    assert out["psnr_closure_median_per_object"] == pytest.approx(0.25)
    assert out["consistency_closure_negative_objects"] == out["psnr_closure_negative_objects"] == 1
    # against ghosting: a is better on all three; b is worse on PSNR, equal on SSIM and LPIPS
    assert out["ours_no_worse_than"]["ghosting"] == {"psnr": 1, "ssim": 2, "lpips": 2}
    # against the initial mesh: a wins PSNR and LPIPS but loses SSIM; b loses PSNR only
    assert out["ours_no_worse_than"]["backbone"] == {"psnr": 1, "ssim": 1, "lpips": 2}
    assert out["stages"]["ours"]["psnr"] == pytest.approx(29.0)
    assert out["stages"]["backbone"]["ssim"] == pytest.approx((0.95 + 0.9) / 2)
    assert "mv_disagreement" not in out["stages"]["backbone"]


def test_gap_closure_of_an_oracle_equal_to_the_baseline_is_nan():
    assert math.isnan(gap_closure(1.0, 2.0, 1.0))
    assert gap_closure(1.0, 1.5, 3.0) == pytest.approx(0.25)


def test_bad_inputs_stop_with_one_line(runs, tmp_path):
    oracle, warped = runs
    with pytest.raises(AnalysisError, match="no stage 'appearance'.*backbone, unproject"):
        closure_analysis(StageRef(oracle, "unproject"), StageRef(warped, "unproject"), StageRef(oracle, "appearance"))
    with pytest.raises(AnalysisError, match="per_object.csv: not found"):
        closure_analysis(StageRef(tmp_path / "nowhere", "unproject"), StageRef(warped, "unproject"),
                         StageRef(warped, "appearance"))
    with pytest.raises(AnalysisError, match="no psnr / mv_disagreement"):
        closure_analysis(StageRef(warped, "backbone"), StageRef(warped, "unproject"), StageRef(warped, "appearance"))



def test_an_oracle_equal_to_the_ghosting_is_warned_about(runs, caplog):
    _, warped = runs
    with caplog.at_level("WARNING"):
        out = closure_analysis(StageRef(warped, "unproject"), StageRef(warped, "unproject"),
                               StageRef(warped, "appearance"))
    assert math.isnan(out["psnr_closure"]) and "--oracle and --ghosting are the same stage" in caplog.text


def test_runs_scored_under_different_protocols_are_warned_about(runs, caplog):
    oracle, warped = runs
    for run, res in ((oracle, 64), (warped, 48)):
        (run / ".hydra").mkdir()
        (run / ".hydra" / "config.yaml").write_text(f"eval:\n  res: {res}\n  elevations: [0, 15, 30]\n")
    from fancy123.eval.analysis import protocol_differences
    assert protocol_differences([oracle, warped, warped]) == ["res"]
    with caplog.at_level("WARNING"):
        closure_analysis(StageRef(oracle, "unproject"), StageRef(warped, "unproject"), StageRef(warped, "appearance"))
    assert "different eval settings (eval.res)" in caplog.text


def test_stage_ref_parsing(tmp_path):
    assert StageRef.parse("runs/x:appearance", "unproject") == StageRef(Path("runs/x"), "appearance")
    assert StageRef.parse("runs/x", "unproject") == StageRef(Path("runs/x"), "unproject")
    odd = tmp_path / "a:b"
    odd.mkdir()
    assert StageRef.parse(str(odd), "unproject") == StageRef(odd, "unproject")


def test_cli_subcommand_writes_json(runs, tmp_path):
    oracle, warped = runs
    out = tmp_path / "closure.json"
    cmd = [sys.executable, "-m", "fancy123.eval.cli", "closure", "--oracle", str(oracle),
           "--ghosting", f"{warped}:unproject", "--ours", str(warped), "--json", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "psnr closure 0.250" in proc.stdout
    result = json.loads(out.read_text())
    assert result["psnr_closure"] == pytest.approx(0.25)
    assert result["inputs"] == {"oracle": f"{oracle}:unproject", "ghosting": f"{warped}:unproject",
                                "ours": f"{warped}:appearance"}
    bad = subprocess.run(cmd[:-2] + ["--ours", f"{oracle}:appearance"], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2
    assert bad.stderr.strip().count("\n") == 0 and "no stage 'appearance'" in bad.stderr


@pytest.mark.parametrize("warp", ["warp3_res256", "warp6_res256"])
def test_reproduces_the_committed_closures(warp, tmp_path):
    """The committed closure files are this computation on the committed per-object CSVs."""
    for name in ("oracle_warp0_res256", warp):
        (tmp_path / name).mkdir()
        shutil.copy(RESULTS / f"{name}_per_object.csv", tmp_path / name / "per_object.csv")
    out = closure_analysis(StageRef(tmp_path / "oracle_warp0_res256", "unproject"),
                           StageRef(tmp_path / warp, "unproject"), StageRef(tmp_path / warp, "appearance"))
    committed = json.loads((RESULTS / f"{warp}_closure.json").read_text())
    assert {k: v for k, v in out.items() if k != "inputs"} == {k: v for k, v in committed.items() if k != "inputs"}
    assert out["objects"] == 35


def test_stage_diagnostics_are_columns_and_summary_means(tmp_path):
    """A scalar a stage records (here a camera search's elevation) is a column of
    per_object.csv and a mean in summary.json, whatever its name; closure still reads the run."""
    rows = [_row("a", "backbone", 20.0), _row("a", "unproject", 30.0, 0.01),
            _row("b", "backbone", 22.0), _row("b", "unproject", 32.0, 0.03)]
    rows[0]["input_elevation_found"], rows[2]["input_elevation_found"] = 10.0, 20.0
    rows[1]["some_plugin_score"], rows[3]["some_plugin_score"] = 1.0, float("nan")
    run = _write_run(tmp_path / "run", rows)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["stages"]["backbone"]["input_elevation_found"] == pytest.approx(15.0)
    assert summary["stages"]["unproject"]["some_plugin_score"] == 1.0  # NaN left out of the mean
    assert "input_elevation_found" not in summary["stages"]["unproject"]
    header = (run / "per_object.csv").read_text().splitlines()[0].split(",")
    assert {"input_elevation_found", "some_plugin_score"} <= set(header)
    out = closure_analysis(StageRef(run, "unproject"), StageRef(run, "unproject"), StageRef(run, "unproject"))
    assert out["objects"] == 2 and "input_elevation_found" not in out["stages"]["ours"]

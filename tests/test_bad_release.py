"""Broken releases: each gets a one-line error naming the file, the field and what was expected,
and no dataset (nor a half-written temporary folder) is left behind."""

from __future__ import annotations

import json
import os
import pickle
from pathlib import Path

import pytest
import torch

from lerobot_dexskills.cli import main
from tests.release_factory import make_release


class RunsCode:
    def __reduce__(self):
        return (os.system, ("touch /tmp/dexskills_pwned",))


def _break(root: Path, case: str) -> tuple[str, str]:
    """Apply one defect; return (file name, text the error must contain)."""
    pt = root / "dataset" / "data_0.pt"
    if case == "truncated":
        pt.write_bytes(pt.read_bytes()[:500])
        return "data_0.pt", "unreadable or truncated"
    if case == "not_pickle":
        pt.write_text("this is not a torch file")
        return "data_0.pt", "not a valid torch file"
    if case == "runs_code":
        pt.write_bytes(pickle.dumps({"label": RunsCode()}))
        return "data_0.pt", "refused"
    data = torch.load(pt, weights_only=True)
    if case == "missing_key":
        del data["action"]
        expect = "[action]: missing key"
    elif case == "wrong_shape":
        data["state_input"] = data["state_input"][:, :80]
        expect = "[state_input]: expected shape"
    elif case == "nan":
        data["feature_input"][3, 7] = float("nan")
        expect = "[feature_input]: 1 NaN/Inf value(s), first at row 3, column 7"
    elif case == "unknown_label":
        data["label"][0] = "Juggle"
        expect = "[label]: row 0: unknown release label 'Juggle'"
    else:
        gt_path = root / "json_file" / "LH_final.json"
        gt = json.loads(gt_path.read_text())
        if case == "overlap":
            gt["LH_1"][1]["start_time"] = gt["LH_1"][0]["end_time"] - 0.5
            expect = "[LH_1]: intervals overlap"
        elif case == "past_end":
            gt["LH_1"][1]["end_time"] = 100.0
            expect = "[LH_1]: interval Grasp [1.5, 100.0) s ends at frame 2000, past the recording's 60 frames"
        elif case == "json_label":
            gt["LH_1"][0]["label"] = "Dance"
            expect = "[LH_1[0].label]: unknown release label 'Dance'"
        gt_path.write_text(json.dumps(gt))
        return "LH_final.json", expect
    torch.save(data, pt)
    return "data_0.pt", expect


CASES = ["truncated", "not_pickle", "runs_code", "missing_key", "wrong_shape", "nan", "unknown_label", "overlap", "past_end", "json_label"]


@pytest.mark.parametrize("case", CASES)
def test_broken_release_is_refused_with_a_clear_error(case, tmp_path, capsys):
    raw = make_release(tmp_path / "raw")
    filename, expect = _break(raw, case)
    out = tmp_path / "out"
    Path("/tmp/dexskills_pwned").unlink(missing_ok=True)
    assert main(["convert", "--raw-dir", str(raw), "--output", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert filename in err and expect in err, err
    assert not out.exists() and not any(p.name.startswith(".out.") for p in tmp_path.iterdir())
    assert not Path("/tmp/dexskills_pwned").exists()


def test_missing_folder_and_existing_output(tmp_path, capsys):
    raw = make_release(tmp_path / "raw")
    (raw / "LH_dataset" / "data_1.pt").rename(tmp_path / "moved.pt")
    (raw / "LH_dataset" / "data_3.pt").rename(tmp_path / "moved3.pt")
    (raw / "LH_dataset").rmdir()
    assert main(["convert", "--raw-dir", str(raw), "--output", str(tmp_path / "out")]) == 2
    assert "LH_dataset: missing folder" in capsys.readouterr().err

    existing = tmp_path / "existing"
    existing.mkdir()
    (existing / "keep.txt").write_text("precious")
    assert main(["convert", "--raw-dir", str(make_release(tmp_path / "raw2")), "--output", str(existing)]) == 2
    assert "output exists; pass --overwrite" in capsys.readouterr().err
    assert (existing / "keep.txt").read_text() == "precious"


def test_failure_after_writing_started_leaves_existing_output_untouched(tmp_path, monkeypatch):
    """A crash midway through writing (with --overwrite) keeps the old output and no temp folder."""
    from conversions import convert as convert_module

    raw = make_release(tmp_path / "raw")
    out = tmp_path / "out"
    assert main(["convert", "--raw-dir", str(raw), "--output", str(out)]) == 0
    before = sorted(p.relative_to(out) for p in out.rglob("*"))

    def explode(*args, **kwargs):
        raise RuntimeError("disk full (simulated)")

    monkeypatch.setattr(convert_module, "write_card", explode)
    assert main(["convert", "--raw-dir", str(raw), "--output", str(out), "--overwrite"]) == 2
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []

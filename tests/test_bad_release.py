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
    gt_path = root / "json_file" / "LH_final.json"
    if case == "aliased_file":
        (root / "dataset" / "data_01.pt").write_bytes((root / "dataset" / "data_1.pt").read_bytes())
        return "data_1.pt", "file number 1 also given by data_01.pt"
    if case == "leading_zero_file":
        (root / "LH_dataset" / "data_3.pt").rename(root / "LH_dataset" / "data_03.pt")
        return "data_03.pt", "leading zero in the file number; expected data_3.pt"
    if case == "duplicate_json_key":
        text = gt_path.read_text()
        gt_path.write_text(text.replace('{', '{"LH_1": [],', 1))
        return "LH_final.json", "[LH_1]: key given twice"
    if case == "leading_zero_key":
        gt_path.write_text(gt_path.read_text().replace('"LH_3"', '"LH_03"'))
        return "LH_final.json", "[LH_03]: expected a key LH_K (K a number without leading zeros"
    if case == "utf16_json":
        gt_path.write_bytes(gt_path.read_text().encode("utf-16"))
        return "LH_final.json", "not UTF-8 text"
    if case == "empty_recording":
        data = torch.load(root / "LH_dataset" / "data_3.pt", weights_only=True)
        torch.save({k: (v[:0] if isinstance(v, torch.Tensor) else []) for k, v in data.items()}, root / "LH_dataset" / "data_3.pt")
        return "data_3.pt", "[label]: 0 samples; expected at least one"
    if case == "no_demonstrations":
        for f in (root / "dataset").glob("*.pt"):
            data = torch.load(f, weights_only=True)
            torch.save({k: (v[:1] if isinstance(v, torch.Tensor) else v[:1]) for k, v in data.items()}, f)
        return "dataset", "rebuild into 0 demonstrations"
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
    elif case == "short_labels":
        data["label"] = data["label"][:-1]
        expect = "[label]: "
    elif case == "unknown_label":
        data["label"][0] = "Juggle"
        expect = "[label]: row 0: unknown release label 'Juggle'"
    else:
        gt = json.loads(gt_path.read_text())
        if case == "overlap":
            gt["LH_1"][1]["start_time"] = gt["LH_1"][0]["end_time"] - 0.5
            expect = "[LH_1]: intervals overlap"
        elif case == "past_end":
            gt["LH_1"][1]["end_time"] = 100.0
            expect = "[LH_1]: interval Grasp [1.5, 100.0) s ends at frame 2000, past the recording's 60 frames"
        elif case == "bool_time":
            gt["LH_1"][0]["start_time"] = True
            expect = "[LH_1[0]]: expected finite times 0 <= start_time < end_time, got True"
        elif case == "json_label":
            gt["LH_1"][0]["label"] = "Dance"
            expect = "[LH_1[0].label]: unknown release label 'Dance'"
        gt_path.write_text(json.dumps(gt))
        return "LH_final.json", expect
    torch.save(data, pt)
    return "data_0.pt", expect


CASES = ["truncated", "not_pickle", "runs_code", "missing_key", "wrong_shape", "nan", "unknown_label", "overlap", "past_end",
         "json_label", "aliased_file", "leading_zero_file", "duplicate_json_key", "leading_zero_key", "utf16_json",
         "empty_recording", "no_demonstrations", "short_labels", "bool_time"]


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

"""`dexskills convert`: the release folder -> two LeRobot datasets, written atomically.

Both datasets are written into a staging folder that `lerobot_dexskills.atomic_output`
renames into place only when everything succeeded: a failed or interrupted conversion
leaves no half dataset, the release is never inside (or around) the output, and an
existing output is replaced only with `overwrite=True`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import datasets as hf_datasets

from conversions.card import card_kwargs, write_card
from conversions.lerobot_format import EpisodeFrames, segments_of, write_dataset
from conversions.long_horizon import Recording, load_recordings
from conversions.primitive_episodes import PrimitiveEpisode, RebuildReport, rebuild_episodes
from conversions.release import (
    GROUND_TRUTH_FILE, LONG_HORIZON_DIR, PRIMITIVES_DIR, ReleaseError, load_ground_truth, load_primitive_samples,
)
from lerobot_dexskills.atomic_output import atomic_output
from lerobot_dexskills.features import canonical_fingertip_quaternions
from lerobot_dexskills.skills import SKILLS

PRIMITIVES, LONG_HORIZON = "primitives", "long_horizon"
REPORT_FILE = "meta/dexskills_conversion.json"  # the conversion's counts, read back by the card and `push`


@dataclass
class ConversionResult:
    output: Path
    primitives: RebuildReport
    recordings: dict[str, dict]  # key -> {task, frames, labelled_frames, segments}
    missing_recordings: list[str]
    primitive_frames: int

    def summary(self) -> str:
        rep = self.primitives
        lines = [f"Converted the DexSkills release into {self.output}", "", "Primitive demonstrations per skill:"]
        lines += [f"  {s.index:2d} {s.name:<18} {rep.demonstrations.get(s.name, 0):3d}" for s in SKILLS]
        lines += [
            f"  total: {sum(rep.demonstrations.values())} demonstrations, {self.primitive_frames} frames "
            f"from {rep.windows} windows in {rep.chains} chains (max pair cost {rep.max_pair_cost:.2f})",
            f"  duplicates dropped: {rep.exact_duplicates} exact copies + {rep.state_duplicates} same-state copies "
            "(the first copy in file order is kept)",
            f"  isolated windows (chain to nothing, not made episodes): {dict(rep.isolated_windows) or 0}",
            f"  unpaired chains: {dict(rep.unpaired_chains) or 0}; feature breaks inside chains: {rep.feature_breaks}",
            "", "Long-horizon recordings:",
        ]
        for key, r in self.recordings.items():
            lines.append(f"  {key:<6} task {r['task'] or '?'}: {r['frames']} frames, {r['labelled_frames']} labelled, {r['segments']} segments")
        if self.missing_recordings:
            lines.append(f"  skipped (in {GROUND_TRUTH_FILE} but no {LONG_HORIZON_DIR}/data_K.pt): {', '.join(self.missing_recordings)}")
        return "\n".join(lines)


# Both write the release's features with canonical fingertip quaternions (see
# `lerobot_dexskills.features`), the form in which the robot and the simulator compute them.
def _primitive_frames(ep: PrimitiveEpisode) -> EpisodeFrames:
    n = len(ep)
    return EpisodeFrames(ep.state, canonical_fingertip_quaternions(ep.features), ep.action, np.full(n, ep.skill.index),
                         ep.sample_index, [ep.skill.name] * n, [(ep.skill.name, 0, n)])


def _recording_frames(rec: Recording) -> EpisodeFrames:
    n = len(rec.state)
    return EpisodeFrames(rec.state, canonical_fingertip_quaternions(rec.features), rec.action, rec.labels, np.arange(n),
                         [rec.description] * n, segments_of(rec.labels))


def check_release_dir(raw_dir: Path) -> None:
    for sub in (PRIMITIVES_DIR, LONG_HORIZON_DIR):
        if not (raw_dir / sub).is_dir():
            raise ReleaseError(raw_dir / sub, None, "missing folder; expected a release folder with dataset/, LH_dataset/ and json_file/LH_final.json")


def convert(raw_dir: Path, output: Path, *, repo_prefix: str = "local/dexskills", overwrite: bool = False) -> ConversionResult:
    """Convert `raw_dir` into `output/primitives` and `output/long_horizon` (repo ids `{repo_prefix}_primitives`, ...).

    The output is checked (no overlap with `raw_dir`, writable, not replaced unless
    `overwrite`) before the release is read, and published atomically (`atomic_output`).
    """
    raw_dir, output = Path(raw_dir), Path(output)
    with atomic_output(output, [raw_dir], overwrite=overwrite, tool="dexskills convert") as tmp:
        check_release_dir(raw_dir)
        episodes, report = rebuild_episodes(load_primitive_samples(raw_dir))
        if not episodes:
            raise ReleaseError(raw_dir / PRIMITIVES_DIR, None, f"its {report.windows} windows rebuild into 0 demonstrations "
                               f"({report.chains} chains, none paired); expected chained 3-frame windows of demonstrations")
        recordings, missing = load_recordings(raw_dir, load_ground_truth(raw_dir))
        result = ConversionResult(
            output=output, primitives=report, missing_recordings=missing, primitive_frames=sum(map(len, episodes)),
            recordings={r.key: {"task": r.task.letter if r.task else None, "description": r.description, "frames": len(r.state),
                                "labelled_frames": int((r.labels >= 0).sum()), "segments": len(segments_of(r.labels))} for r in recordings},
        )
        hf_datasets.disable_progress_bars()  # one bar per episode save otherwise
        tmp.mkdir()
        datasets = {
            PRIMITIVES: write_dataset(tmp / PRIMITIVES, f"{repo_prefix}_{PRIMITIVES}", [_primitive_frames(e) for e in episodes]),
            LONG_HORIZON: write_dataset(tmp / LONG_HORIZON, f"{repo_prefix}_{LONG_HORIZON}", [_recording_frames(r) for r in recordings]),
        }
        report_json = {"raw_dir": str(raw_dir.resolve()), "primitives": report.to_dict(),
                       "recordings": result.recordings, "missing_recordings": missing}
        for kind, ds in datasets.items():
            (ds.root / REPORT_FILE).write_text(json.dumps({"kind": kind, **report_json}, indent=2))
            write_card(ds.meta, dataset_card_kwargs(ds.root))
    return result


def dataset_card_kwargs(root: Path) -> dict:
    """Card arguments for a converted dataset, built from its own conversion report."""
    report = json.loads((root / REPORT_FILE).read_text())
    if report["kind"] == LONG_HORIZON:
        rows = ["| episode | recording | task | frames | labelled | segments |", "|---|---|---|---|---|---|"]
        rows += [f"| {i} | {k} | {r['task'] or '?'} | {r['frames']} | {r['labelled_frames']} | {r['segments']} |" for i, (k, r) in enumerate(report["recordings"].items())]
        body = ("One episode per long-horizon recording, in recording-number order; frame i = sample i = time i/20 s. "
                "Ground truth from `json_file/LH_final.json` (frames [int(start*20), int(end*20))); frames outside every "
                "interval are kept with `skill.index = -1`. Each episode's `task` string names its recording and matched "
                "Table II task.\n\n" + "\n".join(rows))
        if report["missing_recordings"]:
            body += f"\n\nSkipped (ground truth without a recording file): {', '.join(report['missing_recordings'])}."
        return card_kwargs("DexSkills long-horizon recordings", body)
    p = report["primitives"]
    rows = ["| skill | demonstrations |", "|---|---|"] + [f"| `{s.name}` | {p['demonstrations'].get(s.name, 0)} |" for s in SKILLS]
    body = (f"One episode per primitive demonstration ({sum(p['demonstrations'].values())} in all), rebuilt from the "
            f"release's {p['windows']} shuffled 3-frame windows ({p['chains']} chains). Dropped duplicates: "
            f"{p['exact_duplicates']} exact copies and {p['state_duplicates']} same-state copies (the first in file order "
            f"is kept). Isolated windows, reported and not converted: {p['isolated_windows'] or 0}. Each frame's `task` is "
            "its skill name.\n\n" + "\n".join(rows))
    return card_kwargs("DexSkills primitive-skill demonstrations", body)

"""ACT baseline (benchmarks/bench_act.py) in miniature: real recording, LeRobot's training loop and
evaluation loop on one task with tiny budgets; the results merge beside the closed loop's."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    spec = importlib.util.spec_from_file_location("bench_act", ROOT / "benchmarks" / "bench_act.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(spec.name, mod)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.timeout(300)
def test_act_trains_evaluates_and_merges_beside_existing_methods(tmp_path):
    bench = _bench()
    from closed_loop import first_demonstrations  # importable once bench_act put examples/ on sys.path

    (tmp_path / "results.json").write_text(json.dumps({"methods": {"oracle_plan_auto": {"per_task": {"task_f": 0.5},
                                                                                      "mean": 0.5}}, "per_skill": {}}))
    result = bench.run(tmp_path, ["task_f"], steps=5, batch_size=8, n_eval=1, eval_start=200_000,
                       attempts={"act_n1": 2, "act_n10": 2})
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["methods"]["oracle_plan_auto"]["mean"] == 0.5 and "per_skill" in saved  # the closed loop's survive
    for method, n in (("act_n1", 1), ("act_n10", 2)):  # both from the same 2 attempts
        entry = saved["methods"][method]
        assert entry["tasks"] == ["task_f"] and entry["demonstrations"] == {"task_f": n}
        assert 0.0 <= entry["per_task"]["task_f"] <= 1.0 and entry["mean"] == entry["per_task"]["task_f"]
        config = json.loads((tmp_path / "act" / "task_f" / method / "train" / "checkpoints" / "last" / "pretrained_model"
                             / "config.json").read_text())
        assert config["type"] == "act" and set(config["input_features"]) == set(bench.INPUTS)  # never skills_done
    assert result["act"]["parameters"] > 0 and "act_n10" in (tmp_path / "act_table.md").read_text()
    # act_n1's demonstration is closed_loop's one demonstration: the first success from DEMO_SEED
    demos = tmp_path / "act" / "demonstrations_2"
    assert {k: v[0] for k, v in bench.demonstrations(demos).items()} == first_demonstrations(demos)
    one = bench.LeRobotDatasetMetadata(bench.REPO_ID, root=tmp_path / "act" / "task_f" / "act_n1" / "dataset")
    assert one.total_episodes == 1  # its own dataset, so its own normalisation statistics
    assert one.total_frames < bench.LeRobotDatasetMetadata(bench.REPO_ID, root=demos).total_frames


def test_undemonstrated_tasks_stay_out_of_the_mean():
    bench = _bench()
    entry = bench.method_entry({"task_f": 0.4}, {"task_b": 0, "task_f": 10})
    assert entry == {"per_task": {"task_f": 0.4}, "mean": 0.4, "tasks": ["task_f"],
                     "demonstrations": {"task_b": 0, "task_f": 10}, "undemonstrated": ["task_b"]}
    assert bench.long_horizon(["task_p", "task_f"]) == ["task_p", "task_f"]
    for names in (["grasp"], ["task_z"], []):
        with pytest.raises(SystemExit, match="not long-horizon tasks"):
            bench.long_horizon(names)

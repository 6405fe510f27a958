"""The closed loop in miniature: record 2 skills, train through the real `lerobot-train`, execute
in LeRobot's evaluation loop; success comes from the env and the per-skill file agrees with it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv
from lerobot_dexskills.envs.tasks import make_task
from lerobot_dexskills.evaluation.sim_eval import _episode_end, _episode_trace, evaluate_in_sim
from lerobot_dexskills.recording import record, record_episode
from lerobot_dexskills.segmentation import plan_from_labels, plan_min_frames
from lerobot_dexskills.skills import skill
from lerobot_dexskills.termination_tuning import first_end

SKILLS = ["reach", "grasp"]
TINY = ["--policy.encoder_dims=[32,32]", "--policy.latent_dim=16", "--policy.label_decoder_dims=[16]", "--policy.skill_bank_hidden_dims=[32]"]


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("closed_loop")
    record(SKILLS, 2, 0, base / "demos", progress=False)
    run = subprocess.run(
        [str(Path(sys.executable).parent / "lerobot-train"), "--policy.type=dexskills", "--policy.device=cpu",
         "--policy.push_to_hub=false", "--dataset.repo_id=local/dexskills_sim", f"--dataset.root={base / 'demos'}",
         f"--output_dir={base / 'train'}", "--steps=3", "--batch_size=16", "--num_workers=0", "--save_freq=3",
         "--wandb.enable=false", *TINY],
        capture_output=True, text=True, timeout=600, env={**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"},
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    return base / "train" / "checkpoints" / "last" / "pretrained_model"


def test_success_comes_from_the_env():
    """Doing nothing never succeeds; the scripted expert does, on the same fresh seeds."""
    for task in SKILLS:
        env = DexSkillsSimEnv(task, render_mode=None, features_per_step=False)
        try:
            for seed in (300, 301):
                env.reset(seed=seed)
                success = False
                for _ in range(env._task.episode_length):
                    _, _, terminated, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
                    success |= bool(info["is_success"])
                assert not success, (task, seed)
            assert sum(record_episode(env, task, s) is not None for s in (300, 301)) > 0, task
        finally:
            env.close()


def test_lerobot_eval_loop_and_the_per_skill_file_agree(checkpoint, tmp_path):
    out = tmp_path / "eval"
    res = evaluate_in_sim(checkpoint, SKILLS, n_episodes=3, start_seed=400, output=out, batch_size=2,
                          policy_overrides={"mode": "plan", "transition": "auto"})
    info = json.loads((out / "eval_info.json").read_text())
    trace = json.loads((out / "skills.json").read_text())["episodes"]
    assert [t["task_group"] for t in info["per_task"]] == SKILLS and len(trace) == 6
    for task_info in info["per_task"]:
        task = task_info["task_group"]
        mine = [e for e in trace if e["task"] == task]
        assert [e["success"] for e in mine] == [bool(s) for s in task_info["metrics"]["successes"]]
        assert [e["seed"] for e in mine] == [400, 401, 402]
        assert res["per_task"][task] == pytest.approx(np.mean(task_info["metrics"]["successes"]))
        for e in mine:
            assert e["skills"][0]["skill"] == task and e["skills"][0]["entered_step"] == 0
            assert (e["failed_skill"] is None) == e["success"]
            assert 1 <= e["steps"] <= make_task(task).episode_length
    assert info["overall"]["n_episodes"] == 6


def test_workers_share_the_tasks_with_the_same_results(checkpoint, tmp_path):
    """Two processes, a task at a time: the same episodes, per-skill file and LeRobot info (its
    overall recomputed over every episode) as one `eval_policy_all` over both tasks."""
    infos, traces = [], []
    for workers in (1, 2):
        out = tmp_path / str(workers)
        evaluate_in_sim(checkpoint, SKILLS, n_episodes=2, start_seed=410, output=out, batch_size=2, workers=workers,
                        policy_overrides={"mode": "plan", "transition": "auto"})
        infos.append(json.loads((out / "eval_info.json").read_text()))
        traces.append(json.loads((out / "skills.json").read_text()))
    one, two = infos
    assert traces[0] == traces[1] and one["per_task"] == two["per_task"] and one["per_group"] == two["per_group"]
    timing = ("eval_s", "eval_ep_s")
    assert {k: v for k, v in one["overall"].items() if k not in timing} == {k: v for k, v in two["overall"].items() if k not in timing}
    assert set(one["overall"]) == set(two["overall"]) and two["overall"]["n_episodes"] == 4


def test_a_rendered_run_writes_lerobots_videos(checkpoint, tmp_path):
    res = evaluate_in_sim(checkpoint, SKILLS[:1], n_episodes=1, start_seed=400, output=tmp_path, videos=1,
                          policy_overrides={"mode": "plan", "transition": "auto"})
    videos = sorted((tmp_path / "videos").rglob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000 and len(res["episodes"]) == 1


def test_episode_trace_rules():
    plan = [skill("reach").index, skill("grasp").index]
    r, g = plan
    # 6 steps of reach, then grasp; the env counts reach done at step 4, grasp never seen (success at the end)
    skills = np.array([r] * 6 + [g] * 4 + [r] * 3)
    done = np.array([0] * 4 + [1] * 6 + [0] * 3)
    start = np.array([[0.0]] * 10 + [[1.0]] * 3)  # a new episode (autoreset) from step 10
    trace = _episode_trace("task", 7, plan, skills, done, np.zeros(13, bool), start, True, fps=20)
    assert trace.steps == _episode_end(start) == 10 and trace.success and trace.failed_skill is None
    assert [(s.entered_step, s.goal_step, s.early, s.late) for s in trace.skills] == [(0, 4, False, False), (6, 10, False, False)]
    early = _episode_trace("task", 7, plan, np.array([r] * 2 + [g] * 8), np.zeros(10), np.zeros(10, bool), np.zeros((10, 1)), False, 20)
    assert early.skills[0].early and early.failed_skill == "reach" and not early.success


def test_plan_from_labels_drops_short_flickers():
    assert plan_from_labels(np.array([0] * 20 + [3] * 4 + [0] * 20 + [1] * 30), 10) == [0, 1]
    assert plan_from_labels(np.array([2] * 5 + [4] * 3), 10) == [2]
    # Per skill: a 4-frame run of a skill whose runs may be that short is a step; a 4-frame flicker of a long one is not.
    shortest = np.full(20, 10.0)
    shortest[3] = 3.0
    assert plan_from_labels(np.array([0] * 20 + [3] * 4 + [1] * 30 + [5] * 4 + [1] * 5), shortest) == [0, 3, 1]
    with pytest.raises(ValueError, match="non-empty"):
        plan_from_labels(np.array([], dtype=int), 10)


def test_plan_min_frames_is_half_each_skills_shortest_demonstration():
    import torch

    shortest = torch.linspace(0.2, 4.0, 20)  # s: what a trained policy holds in skill_shortest_s
    policy = SimpleNamespace(skill_shortest_s=shortest, skill_duration_s=4 * shortest, config=SimpleNamespace(fps=20))
    np.testing.assert_allclose(plan_min_frames(policy), 0.5 * shortest.numpy() * 20)


def test_head_loss_is_exact_where_the_goal_was_met_and_a_bound_where_not():
    import torch

    from lerobot_dexskills.termination_tuning import head_loss

    target = torch.tensor([0.5, 0.5, 0.5, 0.5])
    reached = torch.tensor([True, True, False, False])
    # met: 0.2 too long costs 0.2 x 0.2, 0.2 too short 0.8 x 0.2; ran out: more than the bound is free, less costs
    pred = torch.tensor([0.7, 0.3, 1.5, 0.1])
    assert float(head_loss(pred, target, reached, quantile=0.8)) == pytest.approx((0.04 + 0.16 + 0.0 + 0.32) / 4)
    assert float(head_loss(pred, target, reached, quantile=0.5)) == pytest.approx((0.1 + 0.1 + 0.0 + 0.2) / 4)


def test_tune_termination_refits_only_the_heads_on_the_banks_own_rollouts(checkpoint, tmp_path):
    from safetensors.torch import load_file

    from lerobot_dexskills.segmentation import load_policy
    from lerobot_dexskills.termination_tuning import REPORT, tune_termination

    traced = evaluate_in_sim(checkpoint, SKILLS[:1], n_episodes=2, start_seed=500, output=tmp_path / "traced", batch_size=2,
                             trace_inputs=True)
    bank_in = load_policy(checkpoint)[0].bank_in
    assert [x.shape for x in traced["inputs"]] == [(e["steps"], bank_in) for e in traced["episodes"]]
    out = tmp_path / "tuned"
    result = tune_termination(checkpoint, out, tasks=SKILLS, n_episodes=3, start_seed=500, held_out=range(400, 500),
                              batch_size=3, steps=40)
    report = json.loads((out / REPORT).read_text())
    assert set(result.bank_success) == set(SKILLS) and report["seeds"] == [500, 503]
    assert report["frames"]["held_out"] > 0 and report["after"]["train"]["loss"] < report["before"]["train"]["loss"]
    assert set(report["after"]["held_out"]) == {"loss", "episodes", "ends_early", "mean_abs_error_frames"}
    before, after = load_file(checkpoint / "model.safetensors"), load_file(out / "model.safetensors")
    assert before.keys() == after.keys()
    changed = {k for k in before if not (before[k] == after[k]).all()}
    assert changed and all(k.startswith("termination.") for k in changed)
    load_policy(out)  # a complete checkpoint: config and processors copied beside the new weights
    assert {p.name for p in checkpoint.iterdir()} | {REPORT, ".dexskills_output.json"} == {p.name for p in out.iterdir()}


def test_tune_termination_refuses_before_running_anything(checkpoint, tmp_path, capsys):
    from lerobot_dexskills.cli import main as dexskills
    from lerobot_dexskills.termination_tuning import tune_termination

    assert dexskills(["tune-termination", "--policy", str(checkpoint), "--output", str(tmp_path / "cli"), "--seed", "498",
                      "--episodes", "3", "--held-out-seeds", "400:500"]) == 2
    assert "tune-termination: error: seeds 498:501 overlap the held-out seeds 400:500" in capsys.readouterr().err

    with pytest.raises(ValueError, match="overlap the held-out seeds 400:500"):
        tune_termination(checkpoint, tmp_path / "a", tasks=SKILLS, n_episodes=3, start_seed=498, held_out=range(400, 500))
    with pytest.raises(ValueError, match="primitive tasks .* not task_a"):
        tune_termination(checkpoint, tmp_path / "b", tasks=["reach", "task_a"], n_episodes=1, start_seed=0)
    with pytest.raises(ValueError, match="overlap"):
        tune_termination(checkpoint, checkpoint / "tuned", tasks=SKILLS, n_episodes=1, start_seed=0)
    assert not any((tmp_path / name).exists() for name in ("a", "b", "cli")) and not (checkpoint / "tuned").exists()


@pytest.mark.parametrize(("frames", "end"), [(1, 1), (2, 4), (3, 6)])
def test_tuning_report_ends_a_skill_where_the_auto_rule_would(frames, end):
    said = np.array([1.0, 0.0, 1.0, 0.0, 0.0, 1.0])  # the head's time left at each frame (s)
    assert first_end(said, 0.025, frames) == end  # 6 = never: the episode's length

"""The dexskills policy on a simulated skill dataset (18-d action, object pose), through LeRobot's own
training loop on tiny budgets: train, reload, act in plan mode, fine-tune, resume; bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from lerobot.datasets import LeRobotDataset
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.optim.optimizers import AdamWConfig
from lerobot.policies import make_pre_post_processors
from torch.utils.data import default_collate
from lerobot_dexskills.policies.dexskills.configuration_dexskills import ENV_STATE, HAPTIC_FEATURES, SKILLS_DONE, STATE, DexSkillsConfig
from lerobot_dexskills.policies.dexskills.modeling_dexskills import DexSkillsPolicy
from lerobot_dexskills.segmentation import load_policy, read_episodes
from lerobot_dexskills.training import InMemoryDataset
from lerobot_dexskills.training import main as dexskills_train
from lerobot_dexskills.skills import skill
from tests.sim_dataset import CONSTANT_STATE_DIM, CONSTANT_VALUE, EDGE_FRAMES, make_sim_dataset

BIN = Path(sys.executable).parent
REPO_ID = "local/dexskills_sim_tiny"
TINY = ["--policy.encoder_dims=[32,32]", "--policy.latent_dim=16", "--policy.label_decoder_dims=[16]", "--policy.skill_bank_hidden_dims=[16]"]
STEPS = 6
REACH, GRASP = skill("reach").index, skill("grasp").index


def flags(root: Path, output: Path, steps: int, *extra: str) -> list[str]:
    return [f"--dataset.repo_id={REPO_ID}", f"--dataset.root={root}", f"--output_dir={output}", f"--steps={steps}",
            "--batch_size=16", "--num_workers=0", "--log_freq=2", f"--save_freq={steps}", "--wandb.enable=false",
            "--policy.push_to_hub=false", "--policy.device=cpu", *extra]


def train_in_process(argv: list[str], monkeypatch) -> dict:
    """`dexskills train` (LeRobot's loop) in this process, keeping the policy and processors it built."""
    import lerobot.scripts.lerobot_train as lerobot_train

    kept: dict = {}
    make_policy, make_processors = lerobot_train.make_policy, lerobot_train.make_pre_post_processors

    def keep_policy(*a, **k):
        kept["policy"] = make_policy(*a, **k)
        return kept["policy"]

    def keep_processors(*a, **k):
        kept["pre"], kept["post"] = make_processors(*a, **k)
        return kept["pre"], kept["post"]

    with monkeypatch.context() as m:
        m.setattr(lerobot_train, "make_policy", keep_policy)
        m.setattr(lerobot_train, "make_pre_post_processors", keep_processors)
        argv_before = list(sys.argv)
        dexskills_train(argv)
        assert sys.argv == argv_before  # `training.main` restores it
    return kept


def checkpoint(output: Path, step: int) -> Path:
    return output / "checkpoints" / f"{step:06d}" / "pretrained_model"


@pytest.fixture(scope="module")
def sim(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("sim") / "skills"
    make_sim_dataset(root)
    return root


@pytest.fixture(scope="module")
def trained(sim, tmp_path_factory) -> dict:
    """A fresh run of the real `lerobot-train --policy.type=dexskills`."""
    out = tmp_path_factory.mktemp("train") / "run"
    args = [str(BIN / "lerobot-train"), "--policy.type=dexskills", *flags(sim, out, STEPS, *TINY)]
    run = subprocess.run(args, capture_output=True, text=True, timeout=600, env={**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"})
    assert run.returncode == 0, run.stderr[-3000:]
    assert "skill_bank_loss" in run.stdout + run.stderr
    return {"output": out}


@pytest.fixture(scope="module")
def tuned(trained, tmp_path_factory) -> dict:
    """`trained` fine-tuned (`--policy.path`, LeRobot gives the normaliser the new dataset's raw stats)
    on a dataset of longer demonstrations, in this process, keeping the policy and processors."""
    longer = tmp_path_factory.mktemp("longer") / "skills"
    make_sim_dataset(longer, length=40, seed=1)
    out = tmp_path_factory.mktemp("finetune") / "run"
    with pytest.MonkeyPatch.context() as mp:
        kept = train_in_process([f"--policy.path={checkpoint(trained['output'], STEPS)}", *flags(longer, out, 2)], mp)
    return {**kept, "output": out, "dataset": longer}


def frames(root: Path, keys=(STATE, HAPTIC_FEATURES, ENV_STATE, SKILLS_DONE)) -> dict[str, dict[str, np.ndarray]]:
    return read_episodes(root, list(keys))


def test_trains_on_simulated_skills_and_reloads_to_the_same_outputs(tuned, sim):
    cfg = tuned["policy"].config
    assert cfg.output_features["action"].shape == (18,) and SKILLS_DONE not in cfg.input_features
    assert cfg.bank_keys == (STATE, HAPTIC_FEATURES, ENV_STATE) and tuned["policy"].bank_in == 27 + 71 + 7 + 1  # pose now, phase
    policy, pre = load_policy(checkpoint(tuned["output"], 2))
    trained_policy = tuned["policy"].eval()
    episode = frames(sim)["episode_0"]
    batch = {k: torch.from_numpy(episode[k]) for k in (STATE, HAPTIC_FEATURES, ENV_STATE)}
    for p in (trained_policy, policy):
        p.config.plan = "reach,grasp"
        p.reset()
    for t in range(len(episode["frame_index"])):
        obs = {k: v[t:t + 1] for k, v in batch.items()}
        a, b = trained_policy.select_action(tuned["pre"](obs)), policy.select_action(pre(obs))
        torch.testing.assert_close(a, b, rtol=0, atol=0)
        assert a.shape == (1, 18) and torch.isfinite(a).all()
    torch.testing.assert_close(policy.skill_duration_s, trained_policy.skill_duration_s)
    assert policy.skill_episodes[[REACH, GRASP]].tolist() == [3, 3]  # reach and grasp, 3 demonstrations each
    assert (policy.skill_episodes == 0).sum() == 18


def test_plan_mode_acts_on_the_robot_and_advances_by_itself(trained, sim):
    policy, pre = load_policy(checkpoint(trained["output"], STEPS))
    _, post = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint(trained["output"], STEPS)))
    policy.config.max_skill_fraction = 1.0
    policy.reset()
    episode = frames(sim)["episode_0"]
    reach_frames = round(float(policy.skill_longest_s[REACH]) * policy.config.fps)  # left then at the latest
    names = []
    for t in range(reach_frames + 5):
        i = t % len(episode["frame_index"])
        obs = {k: torch.from_numpy(episode[k][i:i + 1]) for k in (STATE, HAPTIC_FEATURES, ENV_STATE)} | {"task": ["reach,grasp"]}
        action = post(policy.select_action(pre(obs)))
        assert action.shape == (1, 18) and torch.isfinite(action).all()
        names.append(policy.current_skill[0].name)
    assert names[0] == "reach" and names[-1] == "grasp" and names.index("grasp") <= reach_frames + 1  # decided after a frame


def test_plans_file_and_plans_the_bank_cannot_execute(trained, tmp_path):
    ckpt = checkpoint(trained["output"], STEPS)
    plans = tmp_path / "plans.json"
    plans.write_text(json.dumps({"Pick up the sponge": "reach,grasp", "Wipe": "grasp"}))
    cfg = DexSkillsConfig.from_pretrained(ckpt)
    cfg.plans = str(plans)
    policy = DexSkillsPolicy.from_pretrained(ckpt, config=cfg)
    obs = {k: torch.zeros(2, policy.config.input_features[k].shape[0]) for k in policy.config.input_features}
    policy.select_action(obs | {"task": ["Pick up the sponge", "Wipe"]})
    assert [c.name for c in policy.current_skill] == ["reach", "grasp"] and policy._acting.plan == [[REACH, GRASP], [GRASP]]
    policy.reset()
    with pytest.raises(ValueError, match=r"task\(s\) \['Lift'\] have no plan in .*plans.json"):
        policy.select_action(obs | {"task": ["Lift", "Wipe"]})

    plans.write_text(json.dumps({"Pour": "reach,pour"}))  # pour: a known skill with no demonstrations
    with pytest.raises(ValueError, match=r"names skill\(s\) \['pour'\] that the skill bank has no demonstrations of"):
        DexSkillsPolicy.from_pretrained(ckpt, config=cfg).reset()
    plans.write_text(json.dumps({"Fly": "reach,fly"}))
    with pytest.raises(ValueError, match="unknown skill name"):
        DexSkillsPolicy.from_pretrained(ckpt, config=cfg)
    cfg.plans, cfg.plan = None, "reach,flip"
    with pytest.raises(ValueError, match=r"\['flip'\] that the skill bank has no demonstrations of"):
        DexSkillsPolicy.from_pretrained(ckpt, config=cfg).reset()


def test_oracle_transitions_follow_the_envs_skill_count(trained):
    cfg = DexSkillsConfig.from_pretrained(checkpoint(trained["output"], STEPS))
    cfg.transition, cfg.plan = "oracle", "reach,grasp"
    policy = DexSkillsPolicy.from_pretrained(checkpoint(trained["output"], STEPS), config=cfg)
    obs = {k: torch.zeros(2, policy.config.input_features[k].shape[0]) for k in policy.config.input_features}
    seen = []
    for done in ([0, 0], [1, 0], [2, 1]):
        policy.select_action(obs | {SKILLS_DONE: torch.tensor(done, dtype=torch.float32)[:, None]})
        seen.append([c.name for c in policy.current_skill])
    assert seen == [["reach", "reach"], ["grasp", "reach"], ["grasp", "grasp"]]
    with pytest.raises(ValueError, match="needs 'observation.skills_done'"):
        policy.select_action(obs)


def test_a_release_policy_on_the_simulated_robot_names_both_action_sizes(tmp_path):
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies import make_policy

    from lerobot_dexskills.envs.configs import DexSkillsSimEnvConfig

    cfg = DexSkillsConfig(device="cpu", encoder_dims=(32,), latent_dim=16, label_decoder_dims=(16,), skill_bank_hidden_dims=(16,))
    cfg.input_features = {STATE: PolicyFeature(FeatureType.STATE, (27,)), HAPTIC_FEATURES: PolicyFeature(FeatureType.STATE, (83,))}
    cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, (9,))}
    DexSkillsPolicy(cfg).save_pretrained(tmp_path / "release_policy")
    cfg = DexSkillsConfig.from_pretrained(tmp_path / "release_policy")
    cfg.pretrained_path = tmp_path / "release_policy"
    with pytest.raises(ValueError, match=r"trained with a 9-d action, but the dataset or environment .* has a 18-d action"):
        make_policy(cfg, env_cfg=DexSkillsSimEnvConfig(task="reach"))  # what lerobot-eval does


def _normalised(ckpt: Path, value: float) -> torch.Tensor:
    _, pre = load_policy(ckpt)
    obs = {STATE: torch.zeros(1, 27), HAPTIC_FEATURES: torch.zeros(1, 83), ENV_STATE: torch.zeros(1, 14)}
    obs[STATE][0, CONSTANT_STATE_DIM] = value
    return pre(obs)[STATE][0, CONSTANT_STATE_DIM]


def test_fine_tune_keeps_the_scale_floor_and_takes_the_new_datasets_skill_durations(trained, tuned):
    fresh, fine_tuned = checkpoint(trained["output"], STEPS), checkpoint(tuned["output"], 2)
    for ckpt in (fresh, fine_tuned):  # a dim constant in training is only centred, on both paths
        assert float(_normalised(ckpt, CONSTANT_VALUE + 0.03)) == pytest.approx(0.03, abs=1e-4)
    policy, _ = load_policy(fine_tuned)
    lengths = list(LeRobotDataset(REPO_ID, root=tuned["dataset"]).meta.episodes["length"])
    assert float(policy.skill_duration_s[REACH]) == pytest.approx(np.median(lengths[0::2]) / 20)
    assert float(policy.skill_longest_s[REACH]) == pytest.approx(max(lengths[0::2]) / 20)
    assert float(policy.skill_shortest_s[REACH]) == pytest.approx(min(lengths[0::2]) / 20)
    assert float(policy.skill_duration_s[REACH]) > float(load_policy(fresh)[0].skill_duration_s[REACH]) + 0.5
    assert int(policy.train_step) == STEPS + 2


def test_resume_continues_step_optimizer_and_weights(sim, tmp_path, monkeypatch):
    """6 steps, then `--resume` to 8: the step counter, Adam's state and the weights go on from the
    checkpoint. (Not bit-equal to 8 steps in one go: LeRobot's resumed DataLoader draws its seed from
    the restored RNG, which shifts the augmentation noise.) The schedule ends at step 6, so steps 7-8
    move the weights by the final learning rate only."""
    out = tmp_path / "run"
    schedule = ["--policy.scheduler_warmup_steps=2", "--policy.scheduler_decay_steps=6"]  # not rescaled to --steps
    train_in_process(["--policy.type=dexskills", *flags(sim, out, 6, *TINY, *schedule)], monkeypatch)
    config = checkpoint(out, 6) / "train_config.json"
    train_in_process(["--resume=true", f"--config_path={config}", "--steps=8", "--save_freq=8"], monkeypatch)
    state = checkpoint(out, 8).parent / "training_state"
    assert json.loads((state / "training_step.json").read_text())["step"] == 8
    adam = load_file(state / "optimizer_state.safetensors")
    # The segmenter's parameters learnt from batches 0 and 4, the bank's and heads' from all 8; a fresh
    # optimiser would say 2 for those and nothing for the segmenter (batches 6 and 7 are not its).
    assert {float(v) for k, v in adam.items() if k.endswith("/step")} == {2.0, 8.0}
    before, after = load_file(checkpoint(out, 6) / "model.safetensors"), load_file(checkpoint(out, 8) / "model.safetensors")
    assert int(before["train_step"]) == 6 and int(after["train_step"]) == 8
    moved = max(float((after[k].float() - before[k].float()).abs().max()) for k in before if before[k].is_floating_point())
    assert 0 < moved < 1e-3, moved


def test_in_memory_items_equal_lerobots_over_every_episode_boundary(sim):
    cfg = DexSkillsConfig()
    meta = LeRobotDataset(REPO_ID, root=sim).meta
    ds = LeRobotDataset(REPO_ID, root=sim, delta_timestamps=resolve_delta_timestamps(cfg, meta))
    fast = InMemoryDataset(ds)
    assert len(fast) == len(ds) == ds.num_frames
    batch = fast.__getitems__(list(range(len(ds)))[::-1])[::-1]  # what the DataLoader asks for, one call
    for i in range(len(ds)):  # every frame: each episode's first and last frames are padded windows
        want, got = ds[i], batch[i]
        assert set(got) == set(want), i
        for k, v in want.items():
            if isinstance(v, torch.Tensor):
                assert got[k].dtype == v.dtype and torch.equal(got[k], v), (i, k)
            else:
                assert got[k] == v, (i, k)
    assert bool(fast[0][f"{STATE}_is_pad"][0]) and not bool(fast[10][f"{STATE}_is_pad"].any())


def test_the_dataloaders_batches_are_the_items_collated(sim):
    """torch's DataLoader over `InMemoryDataset` (what lerobot-train builds) gives the batch that
    collating LeRobot's own items gives, whole batches and any other selection of rows alike."""
    cfg = DexSkillsConfig()
    meta = LeRobotDataset(REPO_ID, root=sim).meta
    ds = LeRobotDataset(REPO_ID, root=sim, delta_timestamps=resolve_delta_timestamps(cfg, meta))
    fast = InMemoryDataset(ds)
    order = torch.randperm(len(ds), generator=torch.Generator().manual_seed(0))[:37].tolist()
    loader = torch.utils.data.DataLoader(fast, batch_size=len(order), sampler=order, num_workers=0)
    rows = fast.__getitems__(order)
    picked = [rows[i] for i in (5, 2, 30)]  # not the gathered batch in order: collated row by row
    for got, indices in ((next(iter(loader)), order), (default_collate(picked), [order[i] for i in (5, 2, 30)])):
        want = default_collate([ds[i] for i in indices])
        assert set(got) == set(want)
        for k, v in want.items():
            assert torch.equal(got[k], v) if isinstance(v, torch.Tensor) else got[k] == v, k


def test_the_optimiser_is_adamw_fused():
    """The policy's optimiser preset is LeRobot's AdamW on torch's fused kernel: the same update as
    the per-tensor one, to float rounding."""
    cfg = DexSkillsConfig(device="cpu")
    preset = cfg.get_optimizer_preset()
    params = {name: [torch.nn.Parameter(torch.randn(64, 32, generator=torch.Generator().manual_seed(1)))] for name in ("fused", "plain")}
    fused, plain = preset.build(params["fused"]), AdamWConfig(**{k: v for k, v in vars(preset).items() if k != "fused"}).build(params["plain"])
    assert fused.defaults["fused"] and not plain.defaults["fused"]
    for step in range(5):
        for name, opt in (("fused", fused), ("plain", plain)):
            params[name][0].grad = torch.randn(64, 32, generator=torch.Generator().manual_seed(100 + step))
            opt.step()
    assert torch.allclose(params["fused"][0], params["plain"][0], atol=1e-6)
    assert not torch.equal(params["fused"][0], torch.randn(64, 32, generator=torch.Generator().manual_seed(1)))


def test_the_skill_bank_learns_no_rebuilt_edge_frames(tmp_path):
    """Frames with `release.sample_index == -1` reach `forward` through LeRobot's pipeline only by
    their `index`; their actions must not move the bank's loss."""
    root = tmp_path / "release_like"
    make_sim_dataset(root, action_dim=9, release_column=True)
    cfg = DexSkillsConfig(device="cpu", encoder_dims=(32,), latent_dim=16, label_decoder_dims=(16,), skill_bank_hidden_dims=(16,))
    meta = LeRobotDataset(REPO_ID, root=root).meta
    ds = LeRobotDataset(REPO_ID, root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta))
    from lerobot.policies import make_policy

    policy = make_policy(cfg, ds_meta=meta).eval()
    pre, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=len(ds))))
    edge = (batch["release.sample_index"].reshape(-1) == -1)
    assert edge.sum() == EDGE_FRAMES * 2 * 6 and "release.sample_index" not in pre(batch)  # the pipeline drops it
    _, stats = policy(pre(batch))
    batch["action"][edge] += 100.0  # fabricated actions: nothing the bank may learn from
    _, moved = policy(pre(batch))
    assert stats["skill_bank_loss"] == pytest.approx(moved["skill_bank_loss"])
    assert stats["skill_bank_frames"] == pytest.approx(1 - float(edge.float().mean()))

"""The `dexskills` LeRobot policy: a haptic skill segmenter and a bank of per-skill MLPs.

Training (`forward`): the segmenter (auto-regressive autoencoder + label decoder, or one of the
paper's baselines, see `VARIANTS`) learns skill labels from each frame's `task` string; each
skill's MLP learns the demonstrated action by behaviour cloning on that skill's frames only,
from `config.bank_keys`. Frames that are not released samples (`release.sample_index == -1`:
edge frames the converter rebuilt with a repeated action) are left out of the bank's loss; LeRobot's
pipeline drops that column before `forward`, so the policy reads it from the dataset at
construction and recognises those frames by their `index`. One loss, both parts logged
separately, so one `lerobot-train` run trains everything.

Acting (`select_action`), per batch row:
- `recognise` mode: the skill is the causal smoothing (over `smoothing_window_s`) of the
  segmenter's probabilities on the last frames.
- `plan` mode: the skill follows a sequence (config `plan`, else the row's task in the `plans`
  file, else the row's `task` string). With `transition="operator"` only `next_skill()` advances
  it (the paper's operator); with `transition="oracle"` the env's `observation.skills_done` does.
  With `transition="auto"` the rule learned from the demonstrations is: leave skill s once the
  time spent in it reaches `max_skill_fraction` x its longest demonstration, or earlier (but
  after `min_skill_fraction` x its shortest demonstration) when s's termination head predicts
  less than `termination_left_s` left to its goal on `termination_frames` consecutive frames,
  or the segmenter's causally smoothed
  recognition of the next planned skill reaches `switch_confidence`. A plan naming a skill the
  training data had no demonstration of is refused at `reset()` (before an episode starts).

Termination heads (one small MLP per skill, the bank's inputs -> time left to the goal): a
primitive demonstration ends when its skill's goal is met (its last frame's action meets it), so
each frame's target is the time from it to its episode's last frame, capped at TIME_LEFT_CAP_S
(mean squared error, the same frames as the bank). A skill's duration differs between its starts
(a pre-grasp that first turns the wrist takes eight times one that does not), which no duration
rule can follow; how far the goal is can be seen. A regression, not a "last frame" classifier: in
the bank's hands a classifier of that one frame left lifts and shakes 13-20 frames late, the
regression within a frame of their goals (README, closed loop). The heads see the phase too: some goals are met by holding still (a lift holds the object
up for 1 s), where only the time tells how much is left.
They train only where the episode lengths are known (the policy built with `dataset_meta`, as
`lerobot-train` does) and act only for skills so trained.
A frame with NaN/Inf values is not used: the row holds its last safe action (zeros, i.e. the
dataset's mean action, before the first one) and the fault is counted in `faults` and flagged in
that row's `current_skill`.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import torch
import torch.nn.functional as F  # noqa: N812
from safetensors import safe_open
from torch import Tensor, nn

from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot_dexskills.evaluation.smoothing import CausalSmoother
from lerobot_dexskills.layout import FEATURE_DIM, check_feature_layout
from lerobot_dexskills.policies.dexskills.configuration_dexskills import (
    ENV_STATE, HAPTIC_FEATURES, SKILLS_DONE, DexSkillsConfig,
)
from lerobot_dexskills.policies.dexskills.onnx_acting import OnnxActing
from lerobot_dexskills.policies.dexskills.segmenter import MLP, HapticSegmenter
from lerobot_dexskills.skills import NUM_SKILLS, SKILLS, parse_skill_sequence

_SKILL_BY_NAME = {s.name: s.index for s in SKILLS}
_INT_DTYPES = (torch.uint8, torch.int8, torch.int16, torch.int32, torch.int64)
DEFAULT_SKILL_DURATION_S = 3.0  # used for skills the training data had no demonstration of
# What the demonstrations taught about each skill, saved as buffers: the median duration scales
# the bank's phase input, the shortest and longest bound the auto rule, the count gates plans.
SKILL_FACTS = ("skill_duration_s", "skill_shortest_s", "skill_longest_s", "skill_episodes")
TIME_LEFT_CAP_S = 2.0  # termination targets beyond it are it: how long a skill has still to go matters only near its end


@dataclass
class CurrentSkill:
    """The skill a batch row is executing, for logging."""

    index: int
    name: str
    confidence: float  # smoothed segmenter probability of the recognised skill
    faulted: bool = False  # this frame had NaN/Inf values: the row held its last safe action


@dataclass
class _ActingState:
    """What acting keeps between the frames of an episode, for every batch row. A plain object:
    setting an `nn.Module` attribute costs microseconds (it checks for parameters, buffers and
    submodules), and `select_action` updates these on every frame."""

    smoother: CausalSmoother
    columns: tuple[np.ndarray, np.ndarray] | None = None  # the segmenter's and the bank's input columns
    history: np.ndarray | None = None  # [B, H, frame_dim] normalised segmenter frames, oldest first
    plan: list[list[int]] = field(default_factory=list)
    plan_pos: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    steps_in_skill: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    frames_done: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # consecutive frames its head said "goal reached"
    executed: np.ndarray | None = None  # each row's skill at the last frame
    facts: tuple[np.ndarray, ...] | None = None  # the skill facts as arrays, read at an episode's first frame
    last_action: np.ndarray | None = None
    tasks: list[str] | None = None  # each row's task string, to re-plan a row whose task changes
    current_skill: list[CurrentSkill] = field(default_factory=list)
    bank_inputs: Tensor | None = None  # [B, bank_in] at the last frame


class SkillBank(nn.Module):
    """One MLP per skill, observation -> action; only the MLPs of the skills present in a batch run."""

    def __init__(self, num_skills: int, in_dim: int, hidden_dims: tuple[int, ...], out_dim: int) -> None:
        super().__init__()
        self.mlps = nn.ModuleList(MLP(in_dim, [*hidden_dims, out_dim], final_activation=False) for _ in range(num_skills))
        self._acting = [OnnxActing(m) for m in self.mlps]  # a plain attribute: not in the state dict

    def forward(self, obs: Tensor, skills: Tensor | np.ndarray) -> Tensor:
        """Actions [B, out_dim] of observations [B, in_dim], row i by the MLP of skill `skills[i]`."""
        return self._by_skill(obs, skills, self.mlps)

    def act(self, obs: Tensor, skills: Tensor | np.ndarray) -> Tensor:
        """`forward` for acting: in eval mode each MLP runs through ONNX Runtime (see `OnnxActing`)."""
        return self._by_skill(obs, skills, self.mlps if self.training else self._acting)

    @staticmethod
    def _by_skill(obs: Tensor, skills: Tensor | np.ndarray, mlps) -> Tensor:
        ids = skills.cpu().numpy() if isinstance(skills, Tensor) else np.asarray(skills)
        if len(ids) <= 1 or (ids == ids[0]).all():  # the usual case when acting (no gather / scatter), or no rows at all
            return mlps[int(ids[0]) if len(ids) else 0](obs)
        present, counts = np.unique(ids, return_counts=True)
        order = torch.as_tensor(np.argsort(ids, kind="stable"), device=obs.device)  # rows grouped by skill
        chunks = obs.index_select(0, order).split(counts.tolist())
        out = torch.cat([mlps[s](x) for s, x in zip(present.tolist(), chunks)])
        return out.index_select(0, torch.argsort(order))  # back in the rows' order


class DexSkillsPolicy(PreTrainedPolicy):
    config_class = DexSkillsConfig
    name = "dexskills"

    def __init__(self, config: DexSkillsConfig, dataset_meta=None, **kwargs) -> None:
        if not isinstance(config, DexSkillsConfig):
            raise TypeError(f"DexSkillsPolicy needs a DexSkillsConfig (type 'dexskills'), got a {type(config).__name__} "
                            f"(type {getattr(config, 'type', '?')!r}): is this another policy's checkpoint?")
        super().__init__(config)
        config.validate_features()
        if dataset_meta is not None and int(dataset_meta.fps) != config.fps:
            raise ValueError(
                f"the dataset runs at {dataset_meta.fps} fps but the policy's windows are set for {config.fps} fps; "
                f"set --policy.fps={dataset_meta.fps}"
            )
        if dataset_meta is not None:
            check_feature_layout(config.feature_layout_version, dataset_meta.features, f"the dataset {dataset_meta.root}")
        self.config = config
        kept = [d for d in range(FEATURE_DIM) if d not in set(config.excluded_feature_dims)]
        self.register_buffer("feature_dims", torch.tensor(kept, dtype=torch.long), persistent=False)
        widths = {k: ft.shape[0] for k, ft in config.input_features.items()} | {HAPTIC_FEATURES: len(kept)}
        if ENV_STATE in widths and config.skill_bank_env_state_dims is not None:
            widths[ENV_STATE] = config.skill_bank_env_state_dims  # only the bank reads it
        frame_dim = sum(widths[k] for k in config.segmenter_keys)
        self.frame_dim = frame_dim
        target = config.decoder_target
        self.segmenter = HapticSegmenter(
            input_dim=frame_dim * len(config.input_indices),
            target_dim=frame_dim * len(config.target_indices) if target == "next" else frame_dim * len(config.input_indices),
            num_classes=NUM_SKILLS,
            encoder_dims=config.encoder_dims,
            latent_dim=config.latent_dim,
            n_residual_blocks=config.n_residual_blocks,
            label_decoder_dims=config.label_decoder_dims,
            dropout=config.dropout,
            norm=config.segmenter_norm,
            use_decoder=target is not None,
            autoencoder_dropout=config.pretrain_dropout if config.variant == "pretrained_ae" else None,
        )
        self.bank_in = sum(widths[k] for k in config.bank_keys) + int(config.skill_bank_phase)
        self.action_dim = config.output_features["action"].shape[0]
        self.skill_bank = SkillBank(NUM_SKILLS, self.bank_in, config.skill_bank_hidden_dims, self.action_dim)
        self.termination = SkillBank(NUM_SKILLS, self.bank_in, config.termination_hidden_dims, 1)
        # Saved in checkpoints: the "pre-trained AE" stage counter and what the demonstrations taught
        # (median, shortest and longest duration and number of episodes per skill; -1: trained
        # without dataset metadata).
        self.register_buffer("train_step", torch.zeros((), dtype=torch.long))
        facts = _skill_facts(dataset_meta, config.fps)
        for name, fact in zip(SKILL_FACTS, facts, strict=True):
            self.register_buffer(name, fact)
        # The dataset's facts win over a checkpoint's when fine-tuning on it (`_load_as_safetensor`).
        self._dataset_facts = tuple(f.clone() for f in facts) if dataset_meta is not None else None
        self.register_buffer("fabricated_index", _fabricated_frames(dataset_meta), persistent=False)
        self.register_buffer("episode_length", _episode_lengths(dataset_meta), persistent=False)
        self.register_buffer("class_weight", _class_weights(dataset_meta, config.class_balance), persistent=False)
        self._plans_by_task = _read_plans(config.plans) if config.plans else None
        self.faults = 0
        seg = self.segmenter  # acting's classifier (a plain attribute: not in the state dict)
        self._online_classifier = OnnxActing(nn.Sequential(seg.encoder, seg.residual, seg.label_trunk, seg.label_head))
        self.reset()

    @classmethod
    def _load_as_safetensor(cls, model: "DexSkillsPolicy", model_file: str, map_location: str, strict: bool) -> "DexSkillsPolicy":
        """Always strict: weights that do not fit the config are an error, never silently left random.
        An action size that differs from the dataset's or env's (LeRobot sets `output_features`
        from them before loading) is named as such. Fine-tuning keeps the new dataset's skill facts."""
        _check_action_size(model, model_file)
        try:
            policy = super()._load_as_safetensor(model, model_file, map_location, strict=True)
        except RuntimeError as exc:
            detail = next((line.strip() for line in str(exc).splitlines()[1:] if line.strip()), str(exc))
            raise ValueError(f"{model_file} does not fit this dexskills config ({detail}); "
                             "load a checkpoint with the config.json saved beside it") from None
        if policy._dataset_facts is not None:
            for name, fact in zip(SKILL_FACTS, policy._dataset_facts, strict=True):
                getattr(policy, name).copy_(fact)
        return policy

    def generate_model_card(self, dataset_repo_id: str, model_type: str, license: str | None, tags: list[str] | None,
                            cfg=None, dataset_meta=None):
        """LeRobot's policy card plus what a DexSkills user needs: method, variant, skills, usage."""
        card = super().generate_model_card(dataset_repo_id, model_type, license, [*(tags or []), "dexskills", "haptic"], cfg, dataset_meta)
        c = self.config
        card.text += (
            f"\n\n## DexSkills\n\nHaptic skill segmentation and per-skill behaviour cloning "
            f"([DexSkills](https://arxiv.org/abs/2405.03476), via [lerobot-dexskills](https://github.com/ARQ-CRISP/DexSkills)). "
            f"Segmenter variant `{c.variant}`, window offsets {list(c.window_offsets_s)} s at {c.fps} fps, "
            f"smoothing {c.smoothing_window_s} s; skill bank of {NUM_SKILLS} MLPs {list(c.skill_bank_hidden_dims)}.\n\n"
            "Skills (0-based index: name): " + ", ".join(f"{s.index}: `{s.name}`" for s in SKILLS) + ".\n\n"
            "Segment a recording: `dexskills segment --policy REPO_OR_PATH --dataset ROOT --output DIR`; "
            "act in plan mode with `--policy.plan=reach,grasp,lift_with_grasp`.\n"
        )
        return card

    # -- training ----------------------------------------------------------------------------
    def get_optim_params(self) -> dict:
        return self.parameters()

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        labels = self._labels(batch)
        cfg = self.config
        stats: dict[str, float] = {}
        segmenter_batch = not self.training or int(self.train_step) % cfg.segmenter_update_every == 0
        seg_loss = self._segmenter_loss(batch, labels, stats) if segmenter_batch else None

        real = self._released(batch)
        phase = self._phase(self._timestamps(batch) * cfg.fps, labels)
        bank_obs = self._bank_obs(batch, phase)[real]
        actions = self.skill_bank(bank_obs, labels[real])
        bank_loss = F.mse_loss(actions, batch["action"][real]) if real.any() else actions.sum() * 0
        stats["skill_bank_loss"] = bank_loss.item()
        stats["skill_bank_frames"] = float(real.float().mean())
        loss = cfg.skill_bank_loss_weight * bank_loss
        if seg_loss is not None:
            loss = loss + cfg.segmenter_loss_weight * seg_loss
        if len(self.episode_length) and real.any():
            term = F.mse_loss(self.termination(bank_obs, labels[real]).squeeze(-1), self._time_left(batch)[real])
            loss = loss + cfg.termination_loss_weight * term
            stats["termination_loss"] = term.item()
        if self.training:
            self.train_step += 1
        return loss, stats

    def _segmenter_loss(self, batch: dict[str, Tensor], labels: Tensor, stats: dict[str, float]) -> Tensor:
        """The segmenter's loss on `batch` (label cross-entropy and the autoencoder's reconstruction,
        as the variant trains them), its parts logged into `stats`."""
        cfg = self.config
        x, target, valid = self._windows(batch)
        labelled = torch.ones_like(valid) if cfg.label_padded_windows else self._input_real(batch)
        if self.training:
            x, target = self._augment(x, target)
        out = self.segmenter(x)
        pretraining = cfg.variant == "pretrained_ae" and int(self.train_step) < cfg.pretrain_steps
        if cfg.variant == "pretrained_ae" and not pretraining:  # stage 2: label decoder on the frozen AE
            logits = self.segmenter.label_head(self.segmenter.label_trunk(out.latent.detach()))
        else:
            logits = out.logits
        ce = F.cross_entropy(logits[labelled], labels[labelled], weight=self.class_weight if cfg.class_balance else None,
                             label_smoothing=cfg.label_smoothing) if labelled.any() else logits.sum() * 0
        seg_loss = 0 if pretraining else cfg.classification_weight * ce  # pretraining: the reconstruction alone
        if out.reconstruction is not None and (cfg.variant != "pretrained_ae" or pretraining):
            mse = F.mse_loss(out.reconstruction[valid], target[valid]) if valid.any() else out.reconstruction.sum() * 0
            seg_loss = seg_loss + cfg.reconstruction_weight * mse
            stats["reconstruction_loss"] = mse.item()
        stats["classification_loss"] = ce.item()
        stats["segmenter_accuracy"] = (logits[labelled].argmax(-1) == labels[labelled]).float().mean().item() if labelled.any() else math.nan
        stats["segmenter_loss"] = torch.as_tensor(seg_loss).item()
        return seg_loss

    def _augment(self, x: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
        """A per-window gain and offset shared by every frame of input and target (a session
        shift: `x * (1 + scale) + offset`), plus i.i.d. noise on the input."""
        cfg = self.config
        b = x.shape[0]
        gain = 1 + cfg.scale_noise_std * torch.randn(b, self.frame_dim, device=x.device)
        offset = cfg.offset_noise_std * torch.randn(b, self.frame_dim, device=x.device)

        def shift(w: Tensor) -> Tensor:
            frames = w.shape[1] // self.frame_dim
            return w * gain.repeat(1, frames) + offset.repeat(1, frames)

        return shift(x) + cfg.input_noise_std * torch.randn_like(x), shift(target)

    def _labels(self, batch: dict) -> Tensor:
        tasks = batch.get("task")
        if tasks is None:
            raise ValueError("training batches need each frame's `task` (its skill name); none was given")
        tasks = [tasks] if isinstance(tasks, str) else list(tasks)
        unknown = sorted({t for t in tasks if t not in _SKILL_BY_NAME})
        if unknown:
            raise ValueError(
                f"training frames need skill labels: each frame's task must be a skill name, got {unknown[:3]}; "
                "train on a primitives dataset (`dexskills convert` writes one) or one recorded with skill tasks"
            )
        return torch.tensor([_SKILL_BY_NAME[t] for t in tasks], device=self.train_step.device)

    def _frame(self, batch: dict, i: int) -> Tensor:
        """Segmenter frames at position i of the batch's time axis: [B, frame_dim]."""
        parts = []
        for key in self.config.segmenter_keys:
            x = batch[key][:, i]
            parts.append(x.index_select(-1, self.feature_dims) if key == HAPTIC_FEATURES else x)
        return torch.cat(parts, dim=-1)

    def _windows(self, batch: dict) -> tuple[Tensor, Tensor, Tensor]:
        """Input window, decoder target window and the rows whose input and target frames are all
        real (no padding): the frames the reconstruction loss is computed on."""
        cfg = self.config
        pos = {d: i for i, d in enumerate(cfg.observation_delta_indices)}
        for key in cfg.segmenter_keys:
            if batch[key].ndim != 3 or batch[key].shape[1] != len(pos):
                raise ValueError(
                    f"{key} must be [B, {len(pos)}, D] (frames at offsets {cfg.observation_delta_indices}); got "
                    f"{tuple(batch[key].shape)}: was the dataset made with the policy's delta_timestamps?"
                )
        x = torch.cat([self._frame(batch, pos[d]) for d in cfg.input_indices], dim=-1)
        needed = cfg.input_indices
        if cfg.decoder_target == "next":
            target = torch.cat([self._frame(batch, pos[d]) for d in cfg.target_indices], dim=-1)
            needed = cfg.observation_delta_indices
        else:
            target = x
        return x, target, self._real(batch, needed)

    def _input_real(self, batch: dict) -> Tensor:
        """Rows whose input window frames are all real (no padding before the episode's start)."""
        return self._real(batch, self.config.input_indices)

    def _real(self, batch: dict, offsets: list[int]) -> Tensor:
        """Rows whose frames at `offsets` are real (not padding) in every segmenter key."""
        pos = {d: i for i, d in enumerate(self.config.observation_delta_indices)}
        n = batch[self.config.segmenter_keys[0]].shape[0]
        real = torch.ones(n, dtype=torch.bool, device=batch[self.config.segmenter_keys[0]].device)
        for key in self.config.segmenter_keys:
            if (pad := batch.get(f"{key}_is_pad")) is not None:
                real &= ~pad[:, [pos[d] for d in offsets]].any(-1)
        return real

    def _released(self, batch: dict) -> Tensor:
        """Rows that are real demonstration frames (not rebuilt edge frames, see the module docstring)."""
        n = batch["action"].shape[0]
        if "index" not in batch or not len(self.fabricated_index):
            return torch.ones(n, dtype=torch.bool, device=batch["action"].device)
        index = torch.as_tensor(batch["index"]).reshape(n).to(self.fabricated_index.device)
        return ~torch.isin(index, self.fabricated_index).to(batch["action"].device)

    def _time_left(self, batch: dict) -> Tensor:
        """Seconds from each training frame to its episode's last frame, capped at TIME_LEFT_CAP_S: [B]
        (from `episode_index` and `timestamp`, which LeRobot's pipeline keeps; `frame_index` it drops)."""
        if "episode_index" not in batch:
            raise ValueError("training the termination heads needs each frame's `episode_index` (LeRobot datasets have it); none was given")
        episode = torch.as_tensor(batch["episode_index"]).reshape(-1).long().to(self.episode_length.device)
        frame = torch.round(self._timestamps(batch) * self.config.fps).long().to(self.episode_length.device)
        left = (self.episode_length[episode] - 1 - frame).float() / self.config.fps
        return left.clamp(0.0, TIME_LEFT_CAP_S).to(batch["action"].device)

    def _bank_obs(self, batch: dict, phase: Tensor) -> Tensor:
        """The skill bank's observation at the current frame: [B, bank_in] (single frames [B, D]
        or windows [B, T, D] at `observation_delta_indices`), its phase [B] appended if configured."""
        cfg = self.config
        now = cfg.observation_delta_indices.index(0)
        parts = []
        for key in cfg.bank_keys:
            x = batch[key][:, now] if batch[key].ndim == 3 else batch[key]
            if key == HAPTIC_FEATURES:
                x = x.index_select(-1, self.feature_dims)
            elif key == ENV_STATE and cfg.skill_bank_env_state_dims is not None:
                x = x[..., : cfg.skill_bank_env_state_dims]
            parts.append(x)
        if cfg.skill_bank_phase:
            parts.append(phase.to(parts[0]).reshape(-1, 1))
        return torch.cat(parts, dim=-1)

    def _phase(self, steps: Tensor | np.ndarray, skills: Tensor | np.ndarray) -> Tensor:
        """Frames spent in a skill as a fraction of its median demonstrated duration: [B]."""
        if self._acting.facts is not None and isinstance(steps, np.ndarray):  # acting: numpy costs less than torch's dispatch
            return torch.from_numpy((steps / self.config.fps / self._acting.facts[0][skills]).astype(np.float32))
        steps = torch.as_tensor(steps, dtype=torch.float32, device=self.skill_duration_s.device).reshape(-1)
        skills = torch.as_tensor(skills, device=self.skill_duration_s.device).reshape(-1)
        return steps / self.config.fps / self.skill_duration_s[skills]

    def _timestamps(self, batch: dict) -> Tensor:
        """Each training frame's time in its episode (s): a primitive episode is one skill."""
        if "timestamp" not in batch:
            if self.config.skill_bank_phase:
                raise ValueError("training the skill bank's phase (skill_bank_phase=True) needs each frame's `timestamp` "
                                 "(LeRobot datasets have it); none was given")
            return torch.zeros(batch["action"].shape[0], device=batch["action"].device)
        return torch.as_tensor(batch["timestamp"], dtype=torch.float32).reshape(-1).to(batch["action"].device)

    # -- segmentation ------------------------------------------------------------------------
    @torch.no_grad()
    def skill_probabilities(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """Unsmoothed skill probabilities [B, 20] and the label decoder's features (for t-SNE)
        of normalised windowed frames ([B, T, D] at `observation_delta_indices`)."""
        x, _, _ = self._windows(batch)
        logits, label_features = self._classify(x)
        return logits.softmax(-1), label_features

    def _classify(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Skill logits and label features of input windows, skipping the decoder (inference)."""
        features = self.segmenter.label_trunk(self.segmenter.encode(x))
        return self.segmenter.label_head(features), features

    # -- acting ------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget history, plans and smoothing (LeRobot calls it at every episode start); refuse
        configured plans the bank cannot execute."""
        if self.config.mode == "plan":
            named = [self.config.plan] if self.config.plan else []
            for plan in [*named, *(self._plans_by_task or {}).values()]:
                self._check_plan(plan)
        self._acting = _ActingState(CausalSmoother(self.config.smoothing_window))

    @torch.no_grad()
    def prepare_acting(self) -> None:
        """Build the acting graphs now (the classifier's, and the bank's and termination heads' of
        every skill with demonstrations) rather than at the first frame that needs each: an export
        holds the interpreter for up to a second, longer than a robot's control loop may wait."""
        self.eval()
        device = self.skill_duration_s.device
        self._online_classifier(torch.zeros(1, self.segmenter.input_dim, device=device), int8=self.config.int8_acting)
        obs = torch.zeros(1, self.bank_in, device=device)
        for s in range(NUM_SKILLS):
            if int(self.skill_episodes[s]) != 0:  # -1: trained without metadata, every skill may act
                self.skill_bank.act(obs, [s])
                self.termination.act(obs, [s])

    @property
    def current_skill(self) -> list[CurrentSkill]:
        """Each batch row's skill at the last frame (for logging)."""
        return self._acting.current_skill

    @property
    def bank_inputs(self) -> Tensor | None:
        """What the bank and the termination heads saw at the last frame: [B, bank_in]
        (`termination_tuning` records it)."""
        return self._acting.bank_inputs

    def next_skill(self, rows: list[int] | None = None) -> None:
        """Operator call: advance the plan of the given rows (all by default) to its next skill."""
        n = len(self._acting.plan)
        rows = list(range(n)) if rows is None else list(rows)
        bad = [r for r in rows if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or not 0 <= r < n]
        if bad:
            raise ValueError(f"next_skill rows {bad} are not rows of the current batch (0..{n - 1})"
                             + ("; no episode has started: call select_action first" if n == 0 else ""))
        for r in rows:
            self._advance(r, steps=-1)  # between frames: the next frame is the skill's first

    def _advance(self, row: int, steps: int = 0) -> None:
        """Move the row's plan on; `steps` is its frame count in the new skill (0: this frame is its first)."""
        if self._acting.plan_pos[row] < len(self._acting.plan[row]) - 1:
            self._acting.plan_pos[row] += 1
            self._acting.steps_in_skill[row], self._acting.frames_done[row] = steps, 0

    def _check_plan(self, plan: str | list[int]) -> list[int]:
        """A plan's skill indices; unknown names and skills without demonstrations are errors."""
        skills = [s.index for s in parse_skill_sequence(plan)] if isinstance(plan, str) else plan
        unseen = [SKILLS[s].name for s in skills if int(self.skill_episodes[s]) == 0]
        if unseen:
            taught = [SKILLS[s].name for s in range(NUM_SKILLS) if int(self.skill_episodes[s]) > 0]
            raise ValueError(f"plan {','.join(SKILLS[s].name for s in skills)!r} names skill(s) {unseen} that the skill bank "
                             f"has no demonstrations of; it was trained on {taught}")
        return skills

    def _plans_for(self, tasks: list[str] | None, n: int) -> list[list[int]]:
        """Each row's plan: config `plan`, else the row's task in the `plans` file, else its task string."""
        if self.config.plan is not None:
            return [self._check_plan(self.config.plan)] * n
        if tasks is None:
            raise ValueError("plan mode needs a skill sequence: set --policy.plan or --policy.plans, or send it as the task string")
        if self._plans_by_task is not None:
            missing = sorted({t for t in tasks if t not in self._plans_by_task})
            if missing:
                raise ValueError(f"task(s) {missing} have no plan in {self.config.plans} (it has {sorted(self._plans_by_task)})")
            return [self._check_plan(self._plans_by_task[t]) for t in tasks]
        return [self._check_plan(t) for t in tasks]

    def _acting_inputs(self, batch: dict) -> tuple[np.ndarray, int, list[str] | None]:
        """The observation as one float32 array [B, D] on the host (`acting_keys` side by side),
        its batch size and per-row task strings, every problem a `ValueError` naming the key and
        what was expected. Nothing is changed before this returns, so a refused call leaves the
        policy as it was."""
        obs = {}
        for key in self.config.acting_keys:
            ft = self.config.input_features[key]
            if key not in batch:
                raise ValueError(f"observation is missing {key!r}; the policy acts from {list(self.config.acting_keys)}")
            try:
                x = torch.as_tensor(batch[key])
            except (TypeError, ValueError, RuntimeError) as exc:
                raise ValueError(f"{key} must be a tensor or array of numbers [B, {ft.shape[0]}], got {type(batch[key]).__name__} ({exc})") from None
            if x.dtype == torch.bool or x.is_complex() or not (x.is_floating_point() or x.dtype in _INT_DTYPES):
                raise ValueError(f"{key} must hold real numbers, got dtype {x.dtype}")
            if x.ndim != 2 or x.shape[-1] != ft.shape[0]:
                raise ValueError(f"{key} must be [B, {ft.shape[0]}], got {tuple(x.shape)}")
            obs[key] = (x if x.dtype == torch.float32 and x.device.type == "cpu" else x.to("cpu", torch.float32)).detach().numpy()
        sizes = {k: x.shape[0] for k, x in obs.items()}
        n = next(iter(sizes.values()))
        if len(set(sizes.values())) > 1:
            raise ValueError(f"observation keys have different batch sizes {sizes}; expected one batch size")
        if n == 0:
            raise ValueError("the observation batch is empty (batch size 0); send at least one row")
        if self._acting.history is not None and self._acting.history.shape[0] != n:
            raise ValueError(f"batch size changed from {self._acting.history.shape[0]} to {n} mid-episode; call reset() first")
        tasks = batch.get("task")
        if isinstance(tasks, str):
            tasks = [tasks] * n
        elif tasks is not None:
            tasks = list(tasks)
            if len(tasks) != n or not all(isinstance(t, str) for t in tasks):
                raise ValueError(f"task must be a string or {n} strings (one per row), got {len(tasks)} item(s)")
        return np.concatenate(list(obs.values()), axis=1), n, tasks

    def _safe_inputs(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Inputs clipped to +-`input_clip` (normalised units: training std) where finite; the rows
        whose frame is all finite, and the rows with a clipped value."""
        ok = np.isfinite(x)
        clip = self.config.input_clip
        clipped = ((np.abs(x) > clip) & ok).any(axis=1)
        return np.clip(x, -clip, clip), ok.all(axis=1), clipped

    def _acting_columns(self) -> tuple[np.ndarray, np.ndarray]:
        """Where the segmenter's frame and the bank's inputs (its phase aside) sit among the
        acting inputs, read off `_frame` and `_bank_obs` themselves fed each column's own index:
        acting selects what training does. Acting runs on the host in numpy: at batch 1 a torch
        operation costs microseconds of dispatch, a numpy one a fraction of that."""
        cfg = self.config
        widths = [cfg.input_features[k].shape[0] for k in cfg.acting_keys]
        index = torch.arange(sum(widths), dtype=torch.float64, device=self.feature_dims.device)
        probe = {k: x[None] for k, x in zip(cfg.acting_keys, index.split(widths))}  # [1, D] per key
        frame = self._frame({k: x[:, None] for k, x in probe.items()}, 0)[0]
        bank = self._bank_obs(probe, index.new_zeros(1))[0, : self.bank_in - int(cfg.skill_bank_phase)]
        return frame.long().cpu().numpy(), bank.long().cpu().numpy()

    def _window_from_history(self) -> np.ndarray:
        """The segmenter's input windows [B, input_dim] from the history, edge-padded like LeRobot's loader."""
        history = self._acting.history
        h = history.shape[1]
        idx = [max(0, h - 1 + d) for d in self.config.input_indices]
        return history[:, idx].reshape(len(history), -1)

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """`select_action` as a chunk of one [B, 1, action_dim]. Acting is stateful (the segmenter's
        window history, the plan position), so this is one acting step, exactly as `select_action`:
        call one or the other per frame, never both."""
        return self.select_action(batch).unsqueeze(1)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """One action [B, action_dim] (normalised) for single frames [B, D] as `lerobot-eval` sends them.

        Faults (counted in `faults`, flagged in `current_skill`): a frame with NaN/Inf values (the
        row holds its last safe action, its recognition confidence is 0), a value beyond
        +-`input_clip` training std (clipped), an action that comes out non-finite (held)."""
        x, n, tasks = self._acting_inputs(batch)
        cfg, st = self.config, self._acting
        device = self.skill_duration_s.device
        starting = st.history is None
        replan: list[int] = []  # rows starting a plan: all at the first frame, later a row whose task changed
        if cfg.mode == "plan":
            if starting:
                replan = list(range(n))
            elif cfg.plan is None and tasks is not None:
                replan = [r for r in range(n) if st.tasks is None or tasks[r] != st.tasks[r]]
        plans = self._plans_for([tasks[r] for r in replan] if tasks is not None else None, len(replan)) if replan else []

        x, finite, clipped = self._safe_inputs(x)
        if st.columns is None:
            st.columns = self._acting_columns()
        frame = x[:, st.columns[0]]
        if starting:
            # Non-finite values of a first frame enter as 0 (the training mean); later bad frames
            # repeat the row's last frame, so the history, hence every window, stays finite.
            st.history = np.nan_to_num(frame, nan=0.0, posinf=0.0, neginf=0.0)[:, None]
            st.last_action = np.zeros((n, self.action_dim), dtype=np.float32)
            st.plan = [[] for _ in range(n)]
            st.plan_pos = np.zeros(n, dtype=np.int64)
            st.steps_in_skill = np.full(n, -1, dtype=np.int64)  # frames in the executed skill: 0 at this frame
            st.frames_done = np.zeros(n, dtype=np.int64)
            st.executed = None
            st.facts = tuple(getattr(self, name).cpu().numpy() for name in SKILL_FACTS)
        else:
            frame = np.where(finite[:, None], frame, st.history[:, -1])
            keep = -cfg.input_indices[0]
            st.history = np.concatenate([st.history[:, -keep:], frame[:, None]], axis=1)
        for r, plan in zip(replan, plans):
            st.plan[r], st.plan_pos[r], st.steps_in_skill[r], st.frames_done[r] = plan, 0, -1, 0  # 0 at this frame
        st.tasks = tasks
        window = torch.from_numpy(self._window_from_history()).to(device)  # on an accelerator the modules run there
        logits = self._classify(window)[0] if self.training else self._online_classifier(window, int8=cfg.int8_acting)
        recognised, confidence = st.smoother.update(logits.softmax(-1).cpu().numpy())

        st.steps_in_skill += 1
        if cfg.mode == "recognise":
            skills = recognised.copy()
            if st.executed is not None:
                st.steps_in_skill[skills != st.executed] = 0
        else:
            if cfg.transition == "oracle":
                self._oracle_transition(batch)
            skills = self._planned_skills()
        st.executed = skills
        parts = [x[:, st.columns[1]]]
        if cfg.skill_bank_phase:
            parts.append(self._phase(st.steps_in_skill, skills).numpy()[:, None])
        bank_obs = torch.from_numpy(np.nan_to_num(np.concatenate(parts, axis=1), nan=0.0, posinf=0.0, neginf=0.0)).to(device)
        st.bank_inputs = bank_obs  # what the bank and the heads saw (`termination_tuning` records it)
        action = self.skill_bank.act(bank_obs, skills).cpu().numpy()
        held = ~finite | ~np.isfinite(action).all(axis=1)
        faulted = held | clipped
        if faulted.any():
            self.faults += int(faulted.sum())
            logging.warning("dexskills: %d row(s) with NaN/Inf observations or actions (held at the last safe action), "
                            "%d with values beyond %g training std (clipped)", int(held.sum()), int(clipped.sum()), cfg.input_clip)
            action = np.where(held[:, None], st.last_action, action)
            confidence = np.where(finite, confidence, 0.0)
        st.last_action = action
        st.current_skill = [CurrentSkill(int(s), SKILLS[int(s)].name, float(c), bool(f))
                            for s, c, f in zip(skills, confidence, faulted.tolist())]
        if cfg.mode == "plan" and cfg.transition == "auto":  # decides the next frame's skill
            self._auto_transition(recognised, confidence, bank_obs, skills)
        return torch.from_numpy(action.copy()).to(device)  # a copy: the caller may change it in place

    def _planned_skills(self) -> np.ndarray:
        return np.array([plan[pos] for plan, pos in zip(self._acting.plan, self._acting.plan_pos)])

    def _predicted_time_left(self, bank_obs: Tensor, skills: Tensor | np.ndarray) -> Tensor:
        """The termination heads' time left to the goal (s) [B], from the bank's observation (as
        when acting: see `SkillBank.act`)."""
        return self.termination.act(bank_obs, skills).squeeze(-1)

    def _time_left_now(self, bank_obs: Tensor, skills: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """The predicted time left to each row's skill goal for `rows` (a mask; the heads run on
        those only), NaN elsewhere, where the heads are not consulted and for skills whose head was
        not trained (see the module docstring)."""
        left = np.full(len(skills), np.nan)
        rows = rows & (self._acting.facts[3][skills] > 0)
        if self.config.termination_left_s is not None and rows.any():
            obs = bank_obs[torch.as_tensor(rows, device=bank_obs.device)]
            left[rows] = self._predicted_time_left(obs, skills[rows]).detach().cpu().numpy()
        return left

    def _oracle_transition(self, batch: dict) -> None:
        """Plan position = the env's count of completed skills (the last skill once all are done)."""
        if SKILLS_DONE not in batch:
            raise ValueError(f"transition='oracle' needs {SKILLS_DONE!r} in every observation (the env's skill-goal count)")
        done = torch.as_tensor(batch[SKILLS_DONE]).reshape(len(self._acting.plan), -1)[:, 0].nan_to_num(0).cpu().numpy()
        for r, plan in enumerate(self._acting.plan):
            pos = int(np.clip(done[r], 0, len(plan) - 1))
            if pos != self._acting.plan_pos[r]:
                self._acting.plan_pos[r], self._acting.steps_in_skill[r] = pos, 0

    def _auto_transition(self, recognised: np.ndarray, confidence: np.ndarray, bank_obs: Tensor, skills: np.ndarray) -> None:
        """The auto rule of the module docstring, after a frame's action (`bank_obs`: its inputs):
        a row whose skill ends moves on at its next frame."""
        cfg, st = self.config, self._acting
        pos = st.plan_pos
        last = np.array([p >= len(plan) - 1 for plan, p in zip(st.plan, pos)])
        elapsed = st.steps_in_skill / cfg.fps + 1e-6  # the durations are float32 seconds of whole frames
        may_end = ~last & (elapsed >= cfg.min_skill_fraction * st.facts[1][skills])
        must_end = ~last & (elapsed >= cfg.max_skill_fraction * st.facts[2][skills])
        time_left = self._time_left_now(bank_obs, skills, may_end & ~must_end)
        if cfg.termination_left_s is not None:  # NaN (the head not run) counts as "not reached"; None: never
            st.frames_done = np.where(time_left < cfg.termination_left_s, st.frames_done + 1, 0)
        for r in np.flatnonzero(may_end | must_end):
            recognised_next = cfg.switch_confidence is not None and recognised[r] == st.plan[r][pos[r] + 1] and confidence[r] >= cfg.switch_confidence
            goal_reached = st.frames_done[r] >= cfg.termination_frames
            if must_end[r] or recognised_next or goal_reached:
                self._advance(r, steps=-1)


def _skill_episode_lengths(dataset_meta) -> dict[int, list[int]] | None:
    """{skill index: frames of each episode whose task is that skill's name} (None without metadata)."""
    if dataset_meta is None or getattr(dataset_meta, "episodes", None) is None:
        return None
    lengths: dict[int, list[int]] = {}
    for tasks, length in zip(dataset_meta.episodes["tasks"], dataset_meta.episodes["length"]):
        names = [t for t in tasks if t in _SKILL_BY_NAME]
        if len(names) == 1:
            lengths.setdefault(_SKILL_BY_NAME[names[0]], []).append(int(length))
    return lengths


def _class_weights(dataset_meta, exponent: float) -> Tensor:
    """Cross-entropy weight of each skill: (its share of the training frames) ** -exponent, scaled
    so that the mean weight over the training frames is 1 (ones without metadata or at 0)."""
    lengths = _skill_episode_lengths(dataset_meta)
    weights = torch.ones(NUM_SKILLS)
    if lengths is None or exponent == 0:
        return weights
    frames = torch.zeros(NUM_SKILLS, dtype=torch.float64)
    for s, ls in lengths.items():
        frames[s] = sum(ls)
    share = frames / frames.sum()
    w = torch.where(frames > 0, share.clamp_min(1e-12) ** -exponent, torch.zeros_like(share))
    return (w / (w * share).sum()).float()


def _skill_facts(dataset_meta, fps: int) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Median, shortest and longest demonstrated duration (s) and number of episodes of each
    skill (`SKILL_FACTS`), from episodes whose task is a skill name (durations default to
    DEFAULT_SKILL_DURATION_S; counts are -1 without metadata)."""
    durations = torch.full((NUM_SKILLS,), DEFAULT_SKILL_DURATION_S)
    shortest, longest = durations.clone(), durations.clone()
    lengths = _skill_episode_lengths(dataset_meta)
    if lengths is None:
        return durations, shortest, longest, torch.full((NUM_SKILLS,), -1, dtype=torch.long)
    episodes = torch.zeros(NUM_SKILLS, dtype=torch.long)
    for s, ls in lengths.items():
        durations[s], shortest[s], longest[s], episodes[s] = float(np.median(ls)) / fps, min(ls) / fps, max(ls) / fps, len(ls)
    return durations, shortest, longest, episodes


def _episode_lengths(dataset_meta) -> Tensor:
    """Frames of each episode, by episode index (empty without metadata)."""
    if dataset_meta is None or getattr(dataset_meta, "episodes", None) is None:
        return torch.zeros(0, dtype=torch.long)
    lengths = torch.zeros(max(dataset_meta.episodes["episode_index"]) + 1, dtype=torch.long)
    lengths[list(dataset_meta.episodes["episode_index"])] = torch.tensor(list(dataset_meta.episodes["length"]), dtype=torch.long)
    return lengths


def _fabricated_frames(dataset_meta) -> Tensor:
    """Dataset indices of frames with `release.sample_index == -1` (none without that column)."""
    if dataset_meta is None or "release.sample_index" not in getattr(dataset_meta, "features", {}):
        return torch.zeros(0, dtype=torch.long)
    files = sorted((Path(dataset_meta.root) / "data").glob("*/*.parquet"))
    df = pd.concat([pd.read_parquet(f, columns=["index", "release.sample_index"]) for f in files], ignore_index=True)
    sample = np.asarray(df["release.sample_index"].tolist()).reshape(len(df), -1)[:, 0]
    return torch.from_numpy(df["index"].to_numpy()[sample == -1].astype(np.int64))


def _read_plans(path: str) -> dict[str, list[int]]:
    """{task description: skill indices} from a plans JSON file; unknown skill names are errors."""
    try:
        raw = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"--policy.plans={path}: cannot read a JSON plans file ({exc})") from None
    if not isinstance(raw, dict) or not all(isinstance(v, str) for v in raw.values()):
        raise ValueError(f"--policy.plans={path}: expected {{task description: 'skill,skill,...'}}")
    try:
        return {task: [s.index for s in parse_skill_sequence(plan)] for task, plan in raw.items()}
    except ValueError as exc:
        raise ValueError(f"--policy.plans={path}: {exc}") from None


def _check_action_size(model: DexSkillsPolicy, model_file: str) -> None:
    """Name both action sizes when a checkpoint's skill bank does not output the expected action."""
    last = f"skill_bank.mlps.0.{len(model.skill_bank.mlps[0]) - 1}.weight"
    with safe_open(model_file, framework="pt") as f:
        if last not in f.keys():
            return
        trained = f.get_slice(last).get_shape()[0]
    if trained != model.action_dim:
        raise ValueError(
            f"{model_file}: this dexskills policy was trained with a {trained}-d action, but the dataset or environment "
            f"it is used with has a {model.action_dim}-d action. A policy trained on the release (9-d teleoperation "
            "command) cannot drive the simulated robot (18-d [ΔEE, ΔFingertip]): train one on a simulated dataset."
        )

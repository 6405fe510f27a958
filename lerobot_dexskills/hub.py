"""The Hugging Face Hub, through LeRobot: push/pull converted datasets, push trained policies.

Hub failures (offline mode, no network, no token, no permission) become one clear `HubError`
naming what was pushed or pulled; local files are never modified by a push.
"""

from __future__ import annotations

from pathlib import Path

from huggingface_hub.errors import HfHubHTTPError, LocalTokenNotFoundError, OfflineModeIsEnabled
from lerobot.datasets import LeRobotDataset
from requests.exceptions import ConnectionError as RequestsConnectionError


_HUB_ERRORS = (OfflineModeIsEnabled, HfHubHTTPError, LocalTokenNotFoundError, RequestsConnectionError, ConnectionError, TimeoutError)


class HubError(RuntimeError):
    """The Hub could not be reached or refused the request."""


def _explain(exc: BaseException) -> str:
    if isinstance(exc, OfflineModeIsEnabled):
        return "HF_HUB_OFFLINE is set (unset it to reach the Hub)"
    if isinstance(exc, LocalTokenNotFoundError):
        return "no Hugging Face token (run `hf auth login`)"
    return f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"


def push_dataset(root: Path, repo_id: str, *, private: bool | None = None) -> str:
    """Upload the dataset at `root` as `repo_id` (card regenerated from its conversion or
    recording report)."""
    from conversions.convert import dataset_card_kwargs
    from lerobot_dexskills.recording import REPORT_FILE, recording_card_kwargs

    root = Path(root)
    card = recording_card_kwargs(root) if (root / REPORT_FILE).is_file() else dataset_card_kwargs(root)
    dataset = LeRobotDataset(repo_id, root=root, video_backend="pyav")
    try:
        dataset.push_to_hub(private=private, tags=["dexskills"], **card)
    except _HUB_ERRORS as exc:
        raise HubError(f"could not push {root} to the Hub as {repo_id}: {_explain(exc)}; the local dataset is intact") from None
    return f"https://huggingface.co/datasets/{repo_id}"


def pull_dataset(repo_id: str, root: Path) -> LeRobotDataset:
    """Download `repo_id` from the Hub into `root` and open it."""
    try:
        return LeRobotDataset(repo_id, root=root, video_backend="pyav")
    except _HUB_ERRORS as exc:
        raise HubError(f"could not pull {repo_id} from the Hub into {root}: {_explain(exc)}") from None


def push_policy(path: Path, repo_id: str, *, private: bool | None = None) -> str:
    """Upload a saved dexskills policy (weights, config, train config, processors, card) as
    `repo_id` in one commit: the checkpoint folder as saved, plus the card, so a failed push
    leaves the Hub repo as it was (never weights without their processors)."""
    import shutil
    import tempfile

    from huggingface_hub import HfApi
    from lerobot.configs.train import TrainPipelineConfig

    from lerobot_dexskills.policies.dexskills.modeling_dexskills import DexSkillsPolicy

    path = Path(path)
    policy = DexSkillsPolicy.from_pretrained(path)  # refuses anything but a complete dexskills checkpoint
    cfg = TrainPipelineConfig.from_pretrained(path)
    try:
        api = HfApi()
        repo = api.create_repo(repo_id=repo_id, private=private, exist_ok=True).repo_id
        with tempfile.TemporaryDirectory() as tmp:
            staged = Path(tmp) / "policy"
            shutil.copytree(path, staged)
            card = policy.generate_model_card(cfg.dataset.repo_id, policy.config.type, policy.config.license,
                                              policy.config.tags, cfg=cfg)
            card.save(str(staged / "README.md"))
            api.upload_folder(repo_id=repo, repo_type="model", folder_path=staged,
                              commit_message="Upload dexskills policy: weights, config, train config, processors, card")
    except _HUB_ERRORS as exc:
        raise HubError(f"could not push the policy {path} to the Hub as {repo_id}: {_explain(exc)}; the local checkpoint is intact") from None
    return f"https://huggingface.co/{repo_id}"

"""Dataset cards (the dataset's README.md): provenance, skill table, layout, counts."""

from __future__ import annotations

from lerobot.datasets import create_lerobot_dataset_card
from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

from lerobot_dexskills.skills import SKILLS

PAPER = "https://arxiv.org/abs/2405.03476"
SOURCE = "https://github.com/ARQ-CRISP/DexSkills"
_LAYOUT = """\
Per frame, at 20 fps:
- `observation.state` (27): Allegro joint angles (16), tactile norm per fingertip in [0.0293, 1] (4),
  contact flag per fingertip (4), end-effector position (3).
- `observation.haptic_features` (83): EE direction (3, dead-band 0.02), EE velocity (3), EE rotation
  vector (3), EE angular velocity (3), unused zeros (3), 4 fingertip poses (position + quaternion, 28),
  4 fingertip "velocities" (28), triu(log cov) of fingertip positions (6) and velocities (6).
  Velocities are the release's: 6-sample lag with the sign reversed, not physical units.
  Fingertip quaternions are canonical (q and -q are one rotation; the release flips their sign
  in some frames): each in the hemisphere of a fixed reference per fingertip, and their velocity
  dims without the spikes of those flips (`lerobot_dexskills.features.canonical_fingertip_quaternions`).
- `action` (9): the teleoperation command as released (semantics undocumented).
- `skill.index`: 0-based paper skill index, -1 for unlabelled frames.
- `release.sample_index`: the released sample whose newest frame this is, -1 for rebuilt edge frames.
- `task`: the skill's snake_case name (primitives) or the recording's task description (long horizon).
Skill segments are also in `meta/episodes` as SARM-style `subtask_*` / `sparse_subtask_*` columns.
Every dimension is named in `meta/info.json` (`features[...].names`)."""


def skill_table() -> str:
    rows = ["| index | paper # | name | paper name | release name | group | pre |", "|---|---|---|---|---|---|---|"]
    rows += [f"| {s.index} | {s.paper_index} | `{s.name}` | {s.paper_name} | `{s.release_name}` | {s.group} | {s.pre or ''} |" for s in SKILLS]
    return "\n".join(rows)


RELEASE_PROVENANCE = f"""Converted with [lerobot-dexskills]({SOURCE}) from the DexSkills release (Mao, Giudici et al.,
*DexSkills: Skill Segmentation Using Haptic Data for Learning Autonomous Long-Horizon Robotic
Manipulation Tasks*). Teleoperated demonstrations of a UR5 arm with an Allegro hand and four
magnetic fingertip tactile sensors; haptic data only (proprioception + touch)."""


def card_kwargs(title: str, body: str, *, provenance: str = RELEASE_PROVENANCE, layout: str = _LAYOUT) -> dict:
    """Arguments for LeRobot's `create_lerobot_dataset_card` (also passed to `push_to_hub`):
    the release's provenance and layout unless a recorder gives its own."""
    description = f"""## {title}

{provenance}

{body}

### Layout
{layout}

### Skills
{skill_table()}
"""
    return {"dataset_description": description, "paper": PAPER, "url": SOURCE, "license": "apache-2.0"}


def write_card(meta: LeRobotDatasetMetadata, kwargs: dict) -> None:
    card = create_lerobot_dataset_card(tags=["dexskills", "haptic", "tactile", "dexterous-manipulation"], dataset_info=meta.info, repo_id=meta.repo_id, **kwargs)
    (meta.root / "README.md").write_text(str(card))

"""The DexSkills taxonomy: the 20 primitive skills and the long-horizon tasks A-T.

This module is the single definition every other part of the package imports:
paper indices and names (Table I), the release's older label names, groups, the
"Pre" skill that precedes a skill where Table I gives one, plot colours, and the
long-horizon tasks of Table II with the recording-to-task mapping of the release.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Group = Literal["no_touch", "touch"]
ObjectName = Literal["sponge", "package", "bottle"]


@dataclass(frozen=True)
class Skill:
    """One primitive skill of the paper's Table I."""

    paper_index: int  # 1-based, as in the paper
    name: str  # snake_case, the package's canonical name (also the frame `task` string)
    paper_name: str  # as printed in the paper
    release_name: str  # the label string used in the released `.pt` / JSON files
    group: Group
    pre: str | None  # snake_case name of the "Pre" skill that precedes it (Table I), if any
    color: str  # a distinct hex colour for plots, following the paper's hue where it can

    @property
    def index(self) -> int:
        """0-based index: the class id used in datasets (`skill.index`) and models."""
        return self.paper_index - 1


SKILLS: tuple[Skill, ...] = (
    Skill(1, "reach", "Reach", "Reach", "no_touch", None, "#1f4fd6"),
    Skill(2, "setup_position", "Setup Position", "Go_back_to_setup", "no_touch", None, "#d6b71f"),
    Skill(3, "pre_touch", "PreTouch", "Pre_touch", "touch", None, "#f08080"),
    Skill(4, "touch", "Touch", "Touch_object", "touch", "pre_touch", "#ff8c00"),
    Skill(5, "flip", "Flip", "Flip", "touch", None, "#f5f500"),
    Skill(6, "wipe_forth", "Wipe Forth", "Push", "touch", "pre_touch", "#7fdfff"),
    Skill(7, "wipe_back", "Wipe Back", "Pull", "touch", "pre_touch", "#e040e0"),
    Skill(8, "pre_grasp", "PreGrasp", "Pre_grasp", "touch", None, "#b19cd9"),
    Skill(9, "grasp", "Grasp", "Grasp", "touch", "pre_grasp", "#7b1fa2"),
    Skill(10, "lift_with_grasp", "Lift with Grasp", "Lift_with_grasp", "touch", None, "#009688"),
    Skill(11, "transport_forward", "Transport Forward", "Transport_forward", "touch", None, "#8b5a2b"),
    Skill(12, "place", "Place", "Transport_down", "touch", None, "#a4d600"),
    Skill(13, "pre_rotate", "PreRotate", "Pre_rotate", "touch", None, "#808000"),
    Skill(14, "rotate", "Rotate", "Rotate", "touch", "pre_rotate", "#ff5722"),
    Skill(15, "shake_up", "Shake Up", "Shake_a", "touch", None, "#00bcd4"),
    Skill(16, "shake_down", "Shake Down", "Shake_b", "touch", None, "#c2185b"),
    Skill(17, "twist", "Twist", "Twist", "touch", None, "#2e7d32"),
    Skill(18, "vertical_place", "Vertical Place", "Side_place", "touch", None, "#b0b0b0"),
    Skill(19, "pour", "Pour", "Pour", "touch", None, "#404040"),
    Skill(20, "release", "Release", "Release", "touch", None, "#00695c"),
)
NUM_SKILLS = len(SKILLS)
UNLABELLED = -1  # `skill.index` of a frame outside every labelled interval

_BY_NAME = {s.name: s for s in SKILLS}
_BY_RELEASE_NAME = {s.release_name: s for s in SKILLS}


def skill(key: str | int) -> Skill:
    """Look a skill up by snake_case name, paper name, release name or 0-based index."""
    if isinstance(key, int):
        if not 0 <= key < NUM_SKILLS:
            raise KeyError(f"skill index {key} out of range 0..{NUM_SKILLS - 1}")
        return SKILLS[key]
    for table in (_BY_NAME, _BY_RELEASE_NAME):
        if key in table:
            return table[key]
    for s in SKILLS:
        if s.paper_name == key:
            return s
    raise KeyError(f"unknown skill {key!r}; expected one of {[s.name for s in SKILLS]} or a release name")


def from_release_name(release_name: str) -> Skill:
    """Map a label string of the released files (e.g. `Push`) to its skill."""
    try:
        return _BY_RELEASE_NAME[release_name]
    except KeyError:
        raise KeyError(
            f"unknown release label {release_name!r}; expected one of {sorted(_BY_RELEASE_NAME)}"
        ) from None


def parse_skill_sequence(text: str) -> list[Skill]:
    """Parse a comma-separated list of snake_case skill names (`reach,flip,pre_touch`)."""
    names = [part.strip() for part in text.split(",") if part.strip()]
    if not names:
        raise ValueError(f"empty skill sequence {text!r}; expected e.g. 'reach,flip,pre_touch'")
    unknown = [n for n in names if n not in _BY_NAME]
    if unknown:
        raise ValueError(f"unknown skill name(s) {unknown} in {text!r}; expected names from {list(_BY_NAME)}")
    return [_BY_NAME[n] for n in names]


@dataclass(frozen=True)
class LongHorizonTask:
    """One long-horizon task of the paper's Table II."""

    letter: str
    object: ObjectName
    skills: tuple[str, ...]  # snake_case skill names in order

    @property
    def description(self) -> str:
        """A human-readable task string, also the `task` of converted long-horizon frames."""
        return f"task {self.letter} ({self.object}): " + ",".join(self.skills)


def _task(letter: str, obj: ObjectName, *paper_indices: int) -> LongHorizonTask:
    return LongHorizonTask(letter, obj, tuple(SKILLS[i - 1].name for i in paper_indices))


TASKS: dict[str, LongHorizonTask] = {
    t.letter: t
    for t in (
        _task("A", "sponge", 1, 5, 3, 4, 7, 6, 8, 9, 10, 20),
        _task("B", "package", 4, 7, 8, 9, 10, 11, 12, 2),
        _task("C", "bottle", 13, 14, 10, 15, 16, 17, 18),
        _task("D", "sponge", 6, 7, 6, 7, 6, 7),
        _task("E", "bottle", 5, 8, 9, 10, 15, 19),
        _task("F", "bottle", 8, 9, 10, 17),
        _task("G", "bottle", 1, 5, 8, 9),
        _task("H", "package", 15, 16, 15, 12),
        _task("I", "sponge", 16, 15, 16, 20),
        _task("J", "bottle", 9, 10, 17, 20),
        _task("K", "package", 4, 8, 9),
        _task("L", "sponge", 13, 14, 17),
        _task("M", "sponge", 9, 20, 2),
        _task("N", "sponge", 17, 10, 16),
        _task("O", "bottle", 10, 17, 19),
        _task("P", "package", 19, 17, 18),
        _task("Q", "sponge", 5, 8, 2),
        _task("R", "bottle", 1, 13, 2),
        _task("S", "sponge", 18, 10, 20),
        _task("T", "bottle", 10, 17, 18),
    )
}

# Recording key -> task letter, as measured in the release's LAYOUT.md (one-to-one
# matching by edit distance of each recording's labelled sequence to Table II).
RECORDING_TASKS: dict[str, str] = {
    "LH_1": "A", "LH_2": "B", "LH_3": "C", "LH_4": "D", "LH_5": "K",
    "LH_6": "L", "LH_7": "F", "LH_8": "G", "LH_9": "M", "LH_10": "H",
    "LH_11": "I", "LH_12": "N", "LH_13": "O", "LH_14": "P", "LH_15": "Q",
    "LH_16": "R", "LH_17": "S", "LH_18": "J", "LH_19": "E", "LH_20": "T",
}  # fmt: skip


def edit_distance(a: list[str] | tuple[str, ...], b: list[str] | tuple[str, ...]) -> int:
    """Levenshtein distance between two label sequences."""
    prev = list(range(len(b) + 1))
    for i, x in enumerate(a, 1):
        cur = [i]
        for j, y in enumerate(b, 1):
            cur.append(min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (x != y)))
        prev = cur
    return prev[-1]


def match_task(recording_key: str, skill_sequence: list[str] | None) -> LongHorizonTask | None:
    """The Table II task of a recording: the release's mapping for known keys, else the
    task whose skill sequence is nearest by edit distance (None without ground truth)."""
    if recording_key in RECORDING_TASKS:
        return TASKS[RECORDING_TASKS[recording_key]]
    if not skill_sequence:
        return None
    return min(TASKS.values(), key=lambda t: (edit_distance(skill_sequence, t.skills), t.letter))

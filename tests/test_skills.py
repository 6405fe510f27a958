import re

import numpy as np
import pytest

from lerobot_dexskills.skills import (
    NUM_SKILLS, RECORDING_TASKS, SKILLS, TASKS, edit_distance, from_release_name, match_task, parse_skill_sequence, skill,
)


def test_twenty_skills_with_consistent_indices_and_unique_names():
    assert NUM_SKILLS == 20
    assert [s.paper_index for s in SKILLS] == list(range(1, 21))
    assert [s.index for s in SKILLS] == list(range(20))
    for attr in ("name", "paper_name", "release_name", "color"):
        assert len({getattr(s, attr) for s in SKILLS}) == 20, attr
    assert all(re.fullmatch(r"[a-z_]+", s.name) for s in SKILLS)


def test_release_names_of_the_layout_table():
    pairs = {"Push": "wipe_forth", "Pull": "wipe_back", "Transport_down": "place", "Go_back_to_setup": "setup_position",
             "Shake_a": "shake_up", "Shake_b": "shake_down", "Side_place": "vertical_place", "Touch_object": "touch"}
    for old, new in pairs.items():
        assert from_release_name(old).name == new
    with pytest.raises(KeyError, match="unknown release label 'Jump'"):
        from_release_name("Jump")


def test_groups_and_pre_skills_follow_table_one():
    assert [s.name for s in SKILLS if s.group == "no_touch"] == ["reach", "setup_position"]
    pre = {s.name: s.pre for s in SKILLS if s.pre}
    assert pre == {"touch": "pre_touch", "wipe_forth": "pre_touch", "wipe_back": "pre_touch", "grasp": "pre_grasp", "rotate": "pre_rotate"}


def test_plot_colours_are_distinct():
    rgb = np.array([[int(s.color[i : i + 2], 16) for i in (1, 3, 5)] for s in SKILLS], float)
    dist = np.linalg.norm(rgb[:, None] - rgb[None], axis=-1) + np.eye(20) * 1e9
    assert dist.min() > 40


def test_lookup_by_any_name_and_sequence_parsing():
    assert skill("wipe_forth") is skill("Push") is skill("Wipe Forth") is skill(5)
    assert [s.index for s in parse_skill_sequence("reach, flip,pre_touch")] == [0, 4, 2]
    with pytest.raises(ValueError, match="unknown skill name"):
        parse_skill_sequence("reach,jump")
    with pytest.raises(ValueError, match="empty skill sequence"):
        parse_skill_sequence(" , ")


def test_tasks_of_table_two_and_recording_mapping():
    assert sorted(TASKS) == [chr(c) for c in range(ord("A"), ord("U"))]
    assert TASKS["A"].skills == ("reach", "flip", "pre_touch", "touch", "wipe_back", "wipe_forth", "pre_grasp", "grasp", "lift_with_grasp", "release")
    assert TASKS["D"].object == "sponge" and TASKS["C"].object == "bottle" and TASKS["B"].object == "package"
    assert sorted(RECORDING_TASKS.values()) == sorted(TASKS)  # one-to-one
    assert match_task("LH_5", None).letter == "K"
    # an unknown recording is matched by edit distance to Table II
    assert match_task("LH_99", ["pre_rotate", "rotate", "twist"]).letter == "L"
    assert match_task("LH_99", None) is None
    assert edit_distance(["a", "b", "c"], ["a", "c"]) == 1

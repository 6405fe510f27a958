"""Reference numbers and the recording split used to report them honestly.

`TABLE_III` is the paper's "Comparative Performance Evaluation" (20 tasks; the authors' public
release holds 19 recordings, of which `../shared` has 10). The default recipe was compared on
`DEV_RECORDINGS`, but its bench printed `TEST_RECORDINGS` beside them while choosing, so they
are not a clean held-out split.
"""

from __future__ import annotations

TABLE_III_METRICS = ("accuracy", "precision", "recall", "f1", "mean_iou")
TABLE_III: dict[str, tuple[float, float, float, float, float]] = {  # keyed by policy variant
    "dexskills": (0.91, 0.89, 0.85, 0.87, 0.79),
    "pretrained_ae": (0.83, 0.81, 0.76, 0.76, 0.64),
    "feature_recovery": (0.73, 0.64, 0.66, 0.63, 0.56),
    "feature_encoder": (0.83, 0.80, 0.76, 0.75, 0.63),
    "raw_haptic": (0.35, 0.40, 0.37, 0.34, 0.23),
    "calculated_features": (0.76, 0.77, 0.69, 0.69, 0.55),
}
TITLES = {
    "dexskills": "DexSkills", "pretrained_ae": "Pre-trained AE + LD", "feature_recovery": "Feature recovery AE + LD",
    "feature_encoder": "Feature Encoder + LD", "raw_haptic": "Raw haptic data", "calculated_features": "Calculated feature",
}
DEV_RECORDINGS = ("LH_1", "LH_6", "LH_9", "LH_12", "LH_18")
TEST_RECORDINGS = ("LH_4", "LH_7", "LH_10", "LH_15", "LH_20")

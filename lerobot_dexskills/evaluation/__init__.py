"""Evaluation of skill segmentation: the paper's smoothing, metrics and figures.

Names resolve lazily (PEP 562), so the policy's online use of `CausalSmoother` imports
numpy only, not scikit-learn or matplotlib.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from lerobot_dexskills.evaluation.metrics import (
        METRIC_KEYS,
        OVERLAPS,
        labelled_frames,
        pooled_and_per_episode,
        segmentation_metrics,
    )
    from lerobot_dexskills.evaluation.plots import plot_confusion, plot_timeline, plot_tsne
    from lerobot_dexskills.evaluation.smoothing import (
        DEFAULT_WINDOW,
        CausalSmoother,
        smooth_causal,
        smooth_offline,
    )

_EXPORTS = {
    "smoothing": ("DEFAULT_WINDOW", "CausalSmoother", "smooth_causal", "smooth_offline"),
    "metrics": (
        "METRIC_KEYS",
        "OVERLAPS",
        "labelled_frames",
        "pooled_and_per_episode",
        "segmentation_metrics",
    ),
    "plots": ("plot_confusion", "plot_timeline", "plot_tsne"),
}
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = sorted(_MODULE_OF)


def __getattr__(name: str) -> Any:
    if name not in _MODULE_OF:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_MODULE_OF[name]}"), name)


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)

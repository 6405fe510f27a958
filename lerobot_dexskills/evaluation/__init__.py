"""Evaluation of skill segmentation: the paper's smoothing (`smoothing`), metrics (`metrics`),
figures (`plots`) and reference numbers (`paper`). Submodules are imported directly, so the
policy's online smoothing loads numpy only, not scikit-learn or matplotlib."""

"""Experiments joining the model and the estimator: prediction errors, sweeps,
figures, the paper's reproduction and the model-based (ground-truth) HTF."""

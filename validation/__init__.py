"""Experiments joining the model and the estimator: prediction errors, sweeps,
figures, the paper's reproduction and the model-based (ground-truth) HTF."""
from .vhop_data import hopping_orbit, vhop_record, vhop_response
from .experiments import (Identification, IdentConfig, PredictionResult, identification_record, identify,
                          sinusoid_test, step_test, training_fit)
from .theory_htf import theory_htf
from .compare import band_coverage, compare_htfs, plot_comparison
from .design_plots import plot_basins, plot_curve, plot_map, plot_sweep
from .orbit_plot import orbit_title, plot_orbit
from .executors import default_executor
from .sweeps import design_map, ident_sweep, noise_sweep, sinusoid_sweep
from .reproduce import CaseStore, Settings, reproduce

__all__ = ["hopping_orbit", "vhop_record", "vhop_response", "Identification", "IdentConfig", "PredictionResult",
           "identification_record", "identify", "sinusoid_test", "step_test", "training_fit",
           "theory_htf", "band_coverage", "compare_htfs", "plot_comparison", "default_executor",
           "design_map", "ident_sweep", "noise_sweep", "sinusoid_sweep", "orbit_title", "plot_orbit", "plot_map",
           "plot_sweep", "plot_curve", "plot_basins",
           "CaseStore", "Settings", "reproduce"]

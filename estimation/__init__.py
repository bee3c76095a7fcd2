"""Data side of vhop-htf: excitation signals, records, spectra, the HTF
estimator and the HTF object. Works on measured arrays; imports nothing of
the model package."""
from .signals import ChirpTrain, Multisine, chirp, chirp_train, multisine, sinusoid, step
from .record import Record, RecordError
from .htf import HTF
from .estimator import estimate_htf, EstimateInfo
from .options import EstimatorOptions
from .problem import HTFProblem
from .metrics import e_rms, periodic_part_removed
from .marginal import MarginalMode

__all__ = ["ChirpTrain", "Multisine", "chirp", "chirp_train", "multisine", "sinusoid", "step", "Record", "RecordError",
           "HTF", "estimate_htf", "EstimateInfo", "EstimatorOptions", "HTFProblem", "e_rms",
           "periodic_part_removed", "MarginalMode"]

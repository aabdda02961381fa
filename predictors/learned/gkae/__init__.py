"""Graph Koopman autoencoder (GKAE, paper section IV.A) and its ablations.

A correction to constant turn in each UAV's heading frame
(:mod:`predictors.learned.base`), from

* ``features`` (:mod:`predictors.learned.features`): each UAV's own motion in its
  heading frame, and for each pair the relative geometry;
* an encoder (:mod:`.encoders`): the GKAE's gated graph encoder, which learns
  from the relative state whether a neighbour steers a UAV, or the KAE's
  per-UAV encoder;
* a Koopman autoencoder (:mod:`.network`): psi, a stable linear Koopman
  operator (:mod:`.koopman`, fixed or with eigenvalues from an auxiliary
  network), a linear decoder;
* a checked file (:mod:`predictors.learned.fileio`).

``gkae_nograph`` is the shipped GKAE with its graph switched off. Training:
:mod:`predictors.training.trainer`; the shipped models' commands are stored in each
file (``predictor.info["command"]``) and in ``predictors/models/README.md``.
"""

from predictors.learned.gkae.config import ENCODERS, KOOPMAN_KINDS, GKAEConfig
from predictors.learned.gkae.koopman import AuxiliaryKoopman, FixedKoopman
from predictors.learned.gkae.network import KoopmanNet
from predictors.learned.gkae.predictor import GKAENoGraph, GKAEPredictor, KAEPredictor, KoopmanPredictor

MODEL_KINDS = ENCODERS

__all__ = [
    "AuxiliaryKoopman",
    "ENCODERS",
    "FixedKoopman",
    "GKAEConfig",
    "GKAENoGraph",
    "GKAEPredictor",
    "KAEPredictor",
    "KOOPMAN_KINDS",
    "KoopmanNet",
    "KoopmanPredictor",
    "MODEL_KINDS",
]

"""Learned forecasters (torch): the paper's graph Koopman autoencoder (:mod:`.gkae`, with
the ``kae`` and ``gkae_nograph`` ablations) and per-UAV sequence baselines (GRU,
Transformer), on shared heading-frame features and one checked file format."""

"""Predictor evaluation, the one library behind ``covert-uav eval-predictors`` and
``eval-family``: errors on noise-free windows (:mod:`.windows`), on whole flights sensed as
the env senses them (:mod:`.sensed`), per family member (:mod:`.family`), the metrics
(:mod:`.metrics`), and the calibration that builds the shipped error-radius table
(:mod:`.calibration`). Nothing on the run-time path imports this package."""

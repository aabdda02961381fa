"""What the central unit knows about each UAV between sensing instants: the tracker
(a bank of turn-rate Kalman filters), the physical limits every forecast is held to,
and the calibrated error radii looked up at run time."""

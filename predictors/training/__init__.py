"""Training data and training: the swarm-behaviour family, data sets of flights, windows
cut from them, and the one training recipe of every learned forecaster. Nothing on the
run-time path imports this package."""

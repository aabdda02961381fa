"""The ``covert-uav`` command-line tool: simulate, benchmark, train and evaluate."""

__version__ = "0.1.0"

"""Glue for RL libraries that need more than the Gymnasium and PettingZoo APIs.

Each submodule imports its library when it is imported itself, never here, so
``import covert_env`` needs none of them:

* :mod:`covert_env.integrations.benchmarl`: a BenchMARL task
  (``pip install "covert-uav[benchmarl]"``).

Every other library in README's "Using it with your RL library" takes the
envs as they are.
"""

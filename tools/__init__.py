"""Development tools of the project, not part of the installed package: the fuzzers
(:mod:`tools.fuzzing`, :mod:`tools.fuzzing_arrays`, run by ``python -m tools.fuzz``) and
the docs' table generator (``python -m tools.readme_tables``). Run from the repository root."""

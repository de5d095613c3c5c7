"""Experiments over many runs: sweep files, their resumable workers, evaluation of a finished run, reports, statistics and naming."""

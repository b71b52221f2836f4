"""Evaluation of runs: records, summary.json, metrics over many runs, sweeps (`hil evaluate`), reports and plots."""

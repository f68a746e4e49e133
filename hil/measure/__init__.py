"""Figures of a run: tracking metrics, timing statistics, series, the run queue."""

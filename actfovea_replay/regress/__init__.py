"""Regression testing of detectors on stored logs: expectations, checks, metrics, references."""

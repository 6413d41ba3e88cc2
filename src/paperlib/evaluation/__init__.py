"""Scenarios of the paper, metrics, tables and figures."""

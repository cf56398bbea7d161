"""Integrators. A backend steps a formulation and hands the samples to a sink."""

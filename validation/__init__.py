"""Validation: analytic references, comparisons between engines and against baselines, reports."""

"""Evaluation: accuracy metrics of an estimated trajectory against mocap or ground truth (and, from other
modules, comparison tables and figures)."""
from .metrics import Metrics, associate, error_series, evaluate, umeyama_se3

__all__ = ["Metrics", "associate", "error_series", "evaluate", "umeyama_se3"]

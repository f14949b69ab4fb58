"""Baselines evaluated on the same windows and splits as the model.

- ``morrf``: multi-output random forests on push force, object velocity and EE velocity
  (PRIVILEGED: uses signals a force-sensor-free robot does not have).
- ``analytic``: training-free controller model from the EE velocity alone.
- ``trivial``: the training mean, and the oracle 'true label clipped to the training range'.
"""
from phypush_model.baselines.analytic import AnalyticBaseline, ControllerParams, fit_controller
from phypush_model.baselines.morrf import MorrfBaseline
from phypush_model.baselines.trivial import ClippedRangeBaseline, MeanBaseline

__all__ = ["AnalyticBaseline", "ClippedRangeBaseline", "ControllerParams", "MeanBaseline", "MorrfBaseline",
           "fit_controller"]

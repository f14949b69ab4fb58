"""Sim-to-real calibration: score a robot profile against labelled real pushes, fit it, and check
the fit by leaving one condition out (``phypush-data calibrate``).

    from phypush_data.calibrate import CalibrationOptions, calibrate
    from phypush_data.robot import default_profile
    result = calibrate(["real-franka/calibration"], default_profile(), CalibrationOptions(fit=True))
    result.to_dict()["fit"]["summary"], result.profile.to_toml()

It sits on top of ``sim`` (simulation at the labels), ``real``/``recording`` (the labelled real
pushes) and ``convert``'s window rule; nothing below imports it.
"""
from phypush_data.calibrate.calibration import (CalibrationOptions, CalibrationResult, HeldOut, PreparedCondition,
                                                calibrate, score, write_report)
from phypush_data.calibrate.conditions import Condition, RealPush, load_conditions
from phypush_data.calibrate.fit import DEFAULT_PARAMS, FitParameter, FitResult, fit_profile, parse_parameters
from phypush_data.calibrate.noise import NoiseModel, fit_noise
from phypush_data.calibrate.report import ConditionReport, TraceFeatures, compare_condition, trace_features
from phypush_data.calibrate.traces import Trace, TraceRule, cut_trace

__all__ = ["CalibrationOptions", "CalibrationResult", "Condition", "ConditionReport", "DEFAULT_PARAMS",
           "FitParameter", "FitResult", "HeldOut", "NoiseModel", "PreparedCondition", "RealPush", "Trace",
           "TraceFeatures", "TraceRule", "calibrate", "compare_condition", "cut_trace", "fit_noise", "fit_profile",
           "load_conditions", "parse_parameters", "score", "trace_features", "write_report"]

"""Standard formats other tools read: LeRobot v3 datasets (export and import back).

Import cost stays small: polars and pyarrow only; ``lerobot`` itself is never needed.
"""
from phypush_data.export.lerobot import ExportReport, export_lerobot
from phypush_data.export.lerobot_import import ImportReport, import_lerobot

__all__ = ["ExportReport", "ImportReport", "export_lerobot", "import_lerobot"]

"""Recordings → dataset: contact detection and windows, Arrow tables, splits, the parallel build."""
from phypush_data.window import (
    ContactRule,
    WindowError,
    WindowLocation,
    extract_window,
    find_contact_index,
    locate_window,
    trailing_mean,
    window_bounds,
)

__all__ = ["ContactRule", "WindowError", "WindowLocation", "convert", "extract_window", "find_contact_index",
           "locate_window", "trailing_mean", "window_bounds"]


def convert(*args, **kwargs):
    """``phypush_data.convert.build.convert`` (loaded on first use: it pulls in the MCAP reader)."""
    from phypush_data.convert.build import convert as _convert

    return _convert(*args, **kwargs)

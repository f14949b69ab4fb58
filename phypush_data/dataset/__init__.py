"""Versioned Parquet datasets: open, read (polars / numpy / torch), verify, describe, merge.

Needs neither MCAP nor MuJoCo; torch loads only inside ``Dataset.torch``.
"""
from phypush_data.dataset.dataset import Dataset, describe, format_description, open_dataset
from phypush_data.dataset.format import FORMAT_VERSION
from phypush_data.dataset.manifest import content_id, verify
from phypush_data.dataset.merge import merge
from phypush_data.dataset.splits import DomainRanges, SplitRules

__all__ = ["FORMAT_VERSION", "Dataset", "DomainRanges", "SplitRules", "content_id", "describe", "format_description", "merge",
           "open_dataset", "verify"]

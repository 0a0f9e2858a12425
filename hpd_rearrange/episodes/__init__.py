"""Rearrangement episodes (train / easy / hard) as validated, versioned pure data."""

from .schema import EPISODE_SPLITS, EpisodeDataset, EpisodeSpec, load_dataset, save_dataset
from .store import load_episodes, load_split, split_path

__all__ = ["EPISODE_SPLITS", "EpisodeDataset", "EpisodeSpec", "load_dataset", "load_episodes", "load_split",
           "save_dataset", "split_path"]

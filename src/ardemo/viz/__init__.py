"""ardemo.viz: figures. :func:`plot_demonstrations` draws the paper's Figure 3 (raw demonstrations
with key points above the processed ones); :func:`plot_dataset` does it for a dataset; :func:`plot_generated` draws sources with the demonstrations generated from them."""

from .demonstrations import PlotError, plot_dataset, plot_demonstrations, raw_key_indices
from .generation import plot_generated

__all__ = ["PlotError", "plot_dataset", "plot_demonstrations", "plot_generated", "raw_key_indices"]

"""Make the CUDA-built torchvision wheel importable beside the CPU torch wheel (.venv-interop only).

The only torchvision wheels these machines can install are CUDA builds. Under the CPU build of
torch 2.13.0 their compiled extension (``torchvision/_C.so``) does not load, torchvision carries
on without its custom operators, and then ``torchvision/_meta_registrations.py`` fails at import
with ``operator torchvision::nms does not exist`` because it attaches fake (meta) kernels to
operators nobody defined.

This module is imported at interpreter start by a ``.pth`` file that ``scripts/install_interop.sh``
puts in the interop venv. It installs an import hook that runs once, just before the first
``import torchvision``: if the real extension loads, nothing is changed; otherwise the schemas of
torchvision's operators are *declared* (no kernels), so the meta registrations succeed and the
pure-Python parts (transforms, which robomimic and ledataset use) work. Calling one of those ops
(nms, roi_align, ...) still fails, loudly, as it would without the shim. Nothing outside that
venv imports this file.
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys

# The operator schemas of torchvision 0.28 (torchvision/csrc/ops/*.cpp), declared without kernels.
SCHEMAS = (
    "nms(Tensor dets, Tensor scores, float iou_threshold) -> Tensor",
    "qnms(Tensor dets, Tensor scores, float iou_threshold) -> Tensor",
    "roi_align(Tensor input, Tensor rois, float spatial_scale, SymInt pooled_height, SymInt pooled_width, int sampling_ratio, bool aligned) -> Tensor",
    "_roi_align_backward(Tensor grad, Tensor rois, float spatial_scale, SymInt pooled_height, SymInt pooled_width, SymInt batch_size, SymInt channels, SymInt height, SymInt width, int sampling_ratio, bool aligned) -> Tensor",
    "qroi_align(Tensor input, Tensor rois, float input_scale, int input_zero_point, float rois_scale, int rois_zero_point, float spatial_scale, SymInt pooled_height, SymInt pooled_width, int sampling_ratio, bool aligned) -> Tensor",
    "ps_roi_align(Tensor input, Tensor rois, float spatial_scale, SymInt pooled_height, SymInt pooled_width, int sampling_ratio) -> (Tensor, Tensor)",
    "_ps_roi_align_backward(Tensor grad, Tensor rois, Tensor channel_mapping, float spatial_scale, SymInt pooled_height, SymInt pooled_width, int sampling_ratio, SymInt batch_size, SymInt channels, SymInt height, SymInt width) -> Tensor",
    "roi_pool(Tensor input, Tensor rois, float spatial_scale, SymInt pooled_height, SymInt pooled_width) -> (Tensor, Tensor)",
    "_roi_pool_backward(Tensor grad, Tensor rois, Tensor argmax, float spatial_scale, SymInt pooled_height, SymInt pooled_width, SymInt batch_size, SymInt channels, SymInt height, SymInt width) -> Tensor",
    "ps_roi_pool(Tensor input, Tensor rois, float spatial_scale, SymInt pooled_height, SymInt pooled_width) -> (Tensor, Tensor)",
    "_ps_roi_pool_backward(Tensor grad, Tensor rois, Tensor channel_mapping, float spatial_scale, SymInt pooled_height, SymInt pooled_width, SymInt batch_size, SymInt channels, SymInt height, SymInt width) -> Tensor",
    "deform_conv2d(Tensor input, Tensor weight, Tensor offset, Tensor mask, Tensor bias, SymInt stride_h, SymInt stride_w, SymInt pad_h, SymInt pad_w, SymInt dilation_h, SymInt dilation_w, SymInt groups, SymInt offset_groups, bool use_mask) -> Tensor",
    "_deform_conv2d_backward(Tensor grad, Tensor input, Tensor weight, Tensor offset, Tensor mask, Tensor bias, SymInt stride_h, SymInt stride_w, SymInt pad_h, SymInt pad_w, SymInt dilation_h, SymInt dilation_w, SymInt groups, SymInt offset_groups, bool use_mask) -> (Tensor, Tensor, Tensor, Tensor, Tensor)",
)

_library = None  # the torch.library.Library holding the declarations (must stay alive)
declared = False
"""True once the schemas were declared because the real extension did not load."""


def _declare_if_extension_missing(spec: importlib.machinery.ModuleSpec) -> None:
    global _library, declared
    import os

    import torch

    pkg_dir = os.path.dirname(spec.origin or "")
    ext = [f for f in os.listdir(pkg_dir) if f.startswith("_C.") and f.endswith((".so", ".pyd"))] if pkg_dir else []
    if ext:
        try:
            torch.ops.load_library(os.path.join(pkg_dir, ext[0]))
            return  # a matching build: its own operators are there
        except (ImportError, OSError):
            pass
    _library = torch.library.Library("torchvision", "DEF")
    for schema in SCHEMAS:
        _library.define(schema)
    declared = True


class _Hook(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):  # noqa: ANN001, ANN201 - importlib protocol
        if name != "torchvision":
            return None
        sys.meta_path.remove(self)  # once
        spec = importlib.util.find_spec(name)
        if spec is not None:
            _declare_if_extension_missing(spec)
        return spec


if not any(isinstance(f, _Hook) for f in sys.meta_path):
    sys.meta_path.insert(0, _Hook())

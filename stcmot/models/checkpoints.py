"""Load whole-network weights from local files: the authors' STCMOT / FairMOT / CenterNet
checkpoints (by their state-dict names, official-code.md §1.8) or stcmot's own checkpoints."""

from __future__ import annotations

import logging
import os

from torch import nn

from stcmot.backbones._weights import LoadReport, load_state_dict_report, read_checkpoint

log = logging.getLogger(__name__)

# Authors' top-level names -> the names in STCMOTNet.
OFFICIAL_PREFIXES = {
    "base.": "backbone.base.",
    "dla_up.": "backbone.dla_up.",
    "ida_up.": "backbone.ida_up.",
    "hm.": "det.hm.",
    "wh.": "det.wh.",
    "reg.": "det.reg.",
    "id.": "reid.id.",
    "reid_cnn.": "tebm.",
    "hm_cnn.": "tdrm.",
}
# Keys the authors' files carry that no stcmot module has, dropped on purpose.
OFFICIAL_DROPPED = ("base.fc.",)


def load_network_weights(net: nn.Module, path: str | os.PathLike) -> LoadReport:
    """Load a checkpoint into an :class:`~stcmot.models.network.STCMOTNet`; never raises on mismatch.

    The layout is detected from the keys: a ``stcmot fit`` checkpoint (``net.*``), a plain
    stcmot network state dict (``backbone.*``), or an authors' file (``base.*``, ``hm.*``,
    ``reid_cnn.*``, ...). Loading ``ctdet_coco_dla_2x.pth`` fills the backbone, ``wh``, ``reg``
    and the first ``hm`` conv; the 80-class ``hm`` output conv is reported as a shape mismatch,
    and the ReID and temporal heads as missing (they start from their initialisation).

    Returns:
        The :class:`LoadReport` (matched / missing / unexpected / shape mismatches), also logged.

    Raises:
        StcmotError: the file is missing or not a checkpoint.
    """
    state = read_checkpoint(path)
    if any(k.startswith("net.") for k in state):
        prefix_map = {"net.": ""}
        state = {k: v for k, v in state.items() if k.startswith("net.")}
    elif any(k.startswith("backbone.") for k in state):
        prefix_map = None
    else:
        prefix_map = OFFICIAL_PREFIXES
        state = {k: v for k, v in state.items() if not k.startswith(OFFICIAL_DROPPED)}
    report = load_state_dict_report(net, state, prefix_map=prefix_map)
    log.info("loaded %s: %s", path, report.summary())
    return report

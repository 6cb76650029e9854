"""A network composed in plain Python, trained with a plain ``lightning.Trainer``,
checkpointed and reloaded: no recipe anywhere.

    python examples/compose_network.py --data data/synthetic/train --steps 200 --out composed.ckpt

The checkpoint describes each slot of the network (its registry spec, or its class and
constructor arguments), so ``stcmot.load_model("composed.ckpt")`` and ``stcmot track --ckpt``
rebuild it exactly.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import lightning as L
import numpy as np

import stcmot
from stcmot.backbones import BACKBONES
from stcmot.data import PairDataModule
from stcmot.heads import TDRM, TEBM, CenterNetHead, ReIDHead
from stcmot.lit import STCMOTModule
from stcmot.models import STCMOTNet


def compose(num_classes: int = 10, dim: int = 64, input_size=(320, 512)) -> STCMOTNet:
    backbone = BACKBONES.build({"name": "tiny", "out_channels": 32})
    f = backbone.out_channels
    return STCMOTNet(
        backbone,
        CenterNetHead(f, num_classes=num_classes, head_conv=32),
        ReIDHead(f, dim=dim, head_conv=32),
        tebm=TEBM(dim=dim),
        tdrm=TDRM(dim=dim, in_channels=f, num_classes=num_classes, top_k=dim),
        input_size=input_size,
    )


def main(argv=None) -> Path:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, help="a training data set root (stcmot synth)")
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--input-size", default="320x512", help="network input height x width (HxW), multiples of 32")
    p.add_argument("--out", type=Path, default=Path("composed.ckpt"))
    args = p.parse_args(argv)
    size = tuple(int(v) for v in args.input_size.split("x"))

    dm = PairDataModule(train=args.data, input_size=size, batch_size=2, num_workers=0)
    dm.setup("fit")  # counts the identities per class: the ReID classifiers' sizes
    module = STCMOTModule(compose(input_size=size), num_ids=dm.num_ids, lr=1e-3)
    trainer = L.Trainer(
        max_steps=args.steps, accelerator="cpu", logger=False, enable_checkpointing=False
    )
    trainer.fit(module, datamodule=dm)
    trainer.save_checkpoint(args.out)

    net = stcmot.load_model(args.out)  # rebuilt from the checkpoint alone
    frame = np.zeros((size[0], size[1], 3), np.uint8)
    print(f"wrote {args.out}; reloaded {type(net).__name__}: {len(net.step(frame))} detections")
    return args.out


if __name__ == "__main__":
    main()

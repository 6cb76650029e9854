"""stcmot.ops.full_precision: float32 inside autocast, nothing changed outside it."""

from __future__ import annotations

import torch

from stcmot.ops import full_precision


@full_precision
def _dtypes(x, *, y=None):
    """What the body sees: its inputs' dtypes, whether autocast is on, a matmul's dtype."""
    return (
        x.dtype,
        None if y is None else y.dtype,
        torch.is_autocast_enabled("cpu"),
        (x @ x.T).dtype,
    )


def test_under_autocast_the_body_runs_in_float32():
    x = torch.randn(3, 3)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert (x @ x.T).dtype == torch.bfloat16  # autocast is on out here
        assert _dtypes(x.bfloat16(), y=x.half()) == (
            torch.float32,  # positional 16-bit arguments are cast
            torch.float32,  # and keyword ones
            False,  # autocast is off inside
            torch.float32,
        )
        assert torch.is_autocast_enabled("cpu")  # and on again after


def test_without_autocast_nothing_is_cast():
    x = torch.randn(3, 3)
    # a module run wholly in 16 or 64 bits (bf16-true, .half(), .double()) keeps its dtype
    for dtype in (torch.bfloat16, torch.float16, torch.float64, torch.float32):
        assert _dtypes(x.to(dtype), y=x.to(dtype))[:2] == (dtype, dtype)
    assert _dtypes(x)[1] is None

"""The value types of `odv-ilc`'s options (argparse ``type=``): counts and seeds, refused with a
message naming the bound when they are out of range."""

from __future__ import annotations

import argparse


def whole_number(text: str, low: int, hint: str = "") -> int:
    """`text` as an int >= `low` (argparse's error otherwise, with `hint` after the bound)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number >= {low}, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}{hint}")
    return value


def count_arg(text: str) -> int:
    """A count of things or steps: zero of them would give no result (or divide by zero)."""
    return whole_number(text, 1)


def seed_arg(text: str) -> int:
    """A seed: numpy's generators and Gymnasium's reset take non-negative ones."""
    return whole_number(text, 0)


def model_count_arg(text: str) -> int:
    """A number of trained models per algo (for none of them, --rules-only)."""
    return whole_number(text, 1, " (for the rule-based tuners alone use --rules-only)")

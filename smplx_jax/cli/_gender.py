"""`--gender`: which sex of body model a command loads (SMPL-X's neutral, male and female models)."""

from __future__ import annotations

import argparse

GENDER_METAVAR = "neutral|male|female"


def add_gender_option(parser: argparse.ArgumentParser, *, reads_fit: bool = False) -> None:
    """Add `--gender`; not checked by argparse, so that a bad value is one `error:` line from `gender_option`."""
    if reads_fit:
        text = ("sex of the bundled body model to pose the fit with (default: the one the fit records); with --model, "
                "the sex of a file that does not say it")
    else:
        text = ("sex of the body model: the bundled model's neutral (default), male or female variant; with --model, "
                "the sex of a file that does not say it (its gender key or official name SMPLX_MALE... wins, and "
                "another --gender is an error)")
    parser.add_argument("--gender", default=None, metavar=GENDER_METAVAR, help=text)


def gender_option(args: argparse.Namespace, fit: dict | None = None) -> str | None:
    """The checked `--gender` (ValueError naming the option), else the gender `fit` records when the command poses
    a fit with the bundled model (no `--model`), else None (the bundled neutral model, or the file's own)."""
    from smplx_jax.model import check_gender

    if args.gender is not None:
        return check_gender(args.gender, "--gender")
    if fit is not None and getattr(args, "model", None) is None:
        return fit.get("gender")
    return None

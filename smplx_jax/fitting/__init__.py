"""Fitting: the configuration, the terms of the cost, the stages of the recipe, the start, and ``fit``.

Imports the model, cameras, landmarks and solvers floors. A new term is a :class:`Term` subclass in ``_terms.py``
(its residual and, if it has one, its analytic linearisation); a new stage is a :class:`Stage` in the recipe of
:func:`fit_stages` (``_stages.py``), with its data and constants built in ``_problem.py``.
"""

from smplx_jax.fitting._cache import CACHE_ENV, enable_compilation_cache
from smplx_jax.fitting._config import DEFAULT_BODY_WEIGHTS, FitConfig
from smplx_jax.fitting._differentiable import (DifferentiableFit, DifferentiableSettings, FitInputs, FitOutputs,
                                              FitWeights, exact_cost, fit_outputs, prepare_differentiable,
                                              stack_fits)
from smplx_jax.fitting._fit import (FitResult, FitStats, StageStats, fit, posed_keypoints, reprojection_error, run_stage,
                                    solve_settings)
from smplx_jax.fitting._posing import FrameConstants, PosedDerivatives, PosedFrame
from smplx_jax.fitting._problem import FitProblem, prepare
from smplx_jax.fitting._quality import (FitQuality, QualityLimits, QualityWarning, assess_fit, bone_height,
                                        detection_size_px, limb_ratios)
from smplx_jax.fitting._stages import Stage, StageFunction, fit_stages
from smplx_jax.fitting._terms import KeypointTerm, PosePrior, Reprojection, RobustLoss, ShapePrior, Skeleton, Term
from smplx_jax.fitting._variables import FRAME_FIELDS, Layout

__all__ = [
    "CACHE_ENV",
    "DEFAULT_BODY_WEIGHTS",
    "DifferentiableFit",
    "DifferentiableSettings",
    "FRAME_FIELDS",
    "FitConfig",
    "FitInputs",
    "FitOutputs",
    "FitProblem",
    "FitQuality",
    "FitResult",
    "FitStats",
    "FitWeights",
    "FrameConstants",
    "KeypointTerm",
    "Layout",
    "PosePrior",
    "PosedDerivatives",
    "PosedFrame",
    "QualityLimits",
    "QualityWarning",
    "Reprojection",
    "RobustLoss",
    "ShapePrior",
    "Skeleton",
    "Stage",
    "StageFunction",
    "StageStats",
    "Term",
    "assess_fit",
    "bone_height",
    "detection_size_px",
    "enable_compilation_cache",
    "exact_cost",
    "fit",
    "fit_outputs",
    "fit_stages",
    "limb_ratios",
    "posed_keypoints",
    "prepare",
    "prepare_differentiable",
    "reprojection_error",
    "run_stage",
    "solve_settings",
    "stack_fits",
]

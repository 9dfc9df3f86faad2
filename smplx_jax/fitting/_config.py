"""Configuration of the fitter: every weight, iteration count and option, with its unit."""

from __future__ import annotations

import dataclasses

from smplx_jax._records import check_record

DEFAULT_BODY_WEIGHTS = (
    # MediaPipe pose landmarks 0..32. Face points of the pose model are weak (the face part covers them), hips sit
    # higher and wider than SMPL-X's hip joints, hands are handled by the hand part when it is detected.
    0.5, 0.2, 0.3, 0.2, 0.2, 0.3, 0.2, 0.5, 0.5, 0.2, 0.2,  # nose, eyes, ears, mouth
    1.0, 1.0, 1.0, 1.0, 1.0, 1.0,  # shoulders, elbows, wrists
    0.3, 0.3, 0.3, 0.3, 0.3, 0.3,  # pinky, index, thumb knuckles
    0.7, 0.7, 1.0, 1.0, 1.0, 1.0,  # hips, knees, ankles
    0.7, 0.7, 0.7, 0.7,  # heels, foot index
)
"""Per-keypoint weights of the body residual, MediaPipe pose order (33)."""


@dataclasses.dataclass(frozen=True)
class FitConfig:
    """How :func:`smplx_jax.fit` weighs and solves the problem. Residuals are in pixels; costs in pixels squared.

    Total cost = w_body L_body + w_hand L_hand + w_face L_face + w_reg L_reg + temporal terms, where each data term
    L = sum over keypoints k and views c of weight_k / n_k * rho(|proj_c(X_k) - x_ck|^2), n_k the number of views
    that see keypoint k, and rho the robust loss.
    """

    body_weight: float = 1.0
    """w_body: weight of the body keypoint residual."""
    hand_weight: float = 0.5
    """w_hand: weight of the hand landmark residual (both hands)."""
    face_weight: float = 0.2
    """w_face: weight of the face landmark residual."""
    body_confidence_threshold: float = 0.5
    """Body keypoints enter the residual only when their confidence exceeds this (the seed method's 0.5)."""
    part_confidence_threshold: float = 0.0
    """Hand and face landmarks enter when their confidence exceeds this."""
    body_keypoint_weights: tuple[float, ...] = DEFAULT_BODY_WEIGHTS
    """Per-keypoint weights of the 33 body landmarks."""
    face_landmarks: str = "ibug"
    """Which face landmarks enter the face residual: 'ibug' (the 51 iBUG-68 correspondences) or 'all' (every
    mapped landmark of the 478; each weighs ``face_weight``, so the face term weighs about 9x more). 'ibug' is the
    default because 'all' costs about twice the time: on the reference case (4 views, 100 frames, body + hands +
    face, synthetic; ``benchmarks/face_landmarks.py``, 2-core CPU) the steady fit took 1.9x the CPU time (2.1x the
    wall time), the first call 1.25x and the peak memory 1.28x (+360 MB), which would take that case from about 38
    to about 20 frames/s (below the 30 frames/s bar); in exchange the face error fell from 1.80 to 1.27 mm (the 51
    face landmarks) and from 1.85 to 1.26 mm (the 943 face-mesh vertices), the body unchanged (4.1 mm). Choose
    'all' where the face matters and the detector sees it well."""
    robust_loss: str = "cauchy"
    """'cauchy' (rho(s) = sigma^2 log(1 + s / sigma^2)), 'geman_mcclure' (rho(s) = sigma^2 s / (sigma^2 + s)) or
    'l2'; applied per keypoint and view as IRLS weights."""
    robust_scale_px: float = 10.0
    """sigma of the robust loss, pixels: errors well above it stop pulling."""
    start_robust_scale_mm: float = 50.0
    """sigma of the robust loss of the start stage (body against the triangulated skeleton), millimetres."""
    reg_l2_weight: float = 20.0
    """w_reg for the L2 part: px^2 per rad^2 (pose), per unit^2 (betas, expression), multiplied by the count of views."""
    reg_l1_weight: float = 5.0
    """L1 part of the regularisation, px^2 per rad (smoothed |x| with eps = 1e-3)."""
    pose_reg_scale: float = 1.0
    """Relative weight of body pose regularisation."""
    hand_reg_scale: float = 1.0
    """Relative weight of hand pose regularisation (about the model's hand mean)."""
    shape_reg_scale: float = 1.0
    """Relative weight of the betas' prior, w_reg * shape_reg_scale * |betas|^2 paid in every frame (like the pose
    prior), so that it does not fade as the sequence grows: the gaps that pull the shape (where the detector puts
    shoulders, hips and ankles against where the model map puts them) repeat in every frame, so more frames bring no
    new evidence about them. A shape direction the keypoints observe well (stature: about 9 cm of keypoint motion
    per unit) is set by the data, one they barely see (most girths: about 1 mm per unit) stays near the population
    mean. Measured on the shared real sequence (4 views): split over the frames (the earlier rule) the betas reached
    |beta| 6.9 with a 1.33 m chest on a slim man; paid per frame, |beta| <= 0.6, chest 1.00 m, waist 0.80 m."""
    expression_reg_scale: float = 1.0
    """Relative weight of expression (and jaw) regularisation."""
    smooth_joints_weight: float = 2.0e4
    """Temporal term: weight (px^2 per m^2 ... in practice a dimensionless multiplier on metres^2 x 1e4) of second
    differences of joint positions between neighbouring frames."""
    smooth_pose_weight: float = 50.0
    """Temporal term: weight (px^2 per rad^2) of second differences of pose parameters between neighbouring frames."""
    smooth_expression_scale: float = 0.1
    """Second differences of the expression coefficients weigh this fraction of ``smooth_pose_weight``."""
    init_iterations: int = 5
    """Levenberg-Marquardt iterations of the staged start (global placement and body against the 3D skeleton)."""
    iterations: int = 6
    """Levenberg-Marquardt iterations of the full joint solve."""
    cg_iterations: int = 15
    """Preconditioned conjugate-gradient iterations per LM step when frames are coupled."""
    solver_rtol: float = 1e-5
    """optimistix's relative tolerance: a stage stops before its step budget once both its step and the change of
    its residuals are below solver_atol + solver_rtol * |value| (max norm)."""
    solver_atol: float = 1e-7
    """optimistix's absolute tolerance (see ``solver_rtol``)."""
    initial_damping: float = 1e-3
    """Marquardt damping lambda (relative to diag of the Gauss-Newton matrix) of each stage's first step."""
    fit_hands: bool = True
    """Fit finger poses to the hand landmarks."""
    fit_face: bool = True
    """Fit jaw, eyes and expression to the face landmarks."""
    fit_shape: bool = True
    """Refine the shared betas in the joint solve (else keep the bone-length estimate)."""
    window: int = 256
    """Frames per solve window; longer sequences are split into overlapping windows (bounded memory)."""
    window_overlap: int = 16
    """Frames shared by neighbouring windows, blended linearly so that the seams are invisible."""
    swap_repair: bool = True
    """Detect and undo stretches of frames where a view's left and right labels are swapped."""
    reject_other_subject: bool = True
    """Leave out the view-frames whose detections follow someone else (a bystander), found by their torso's
    disagreement with the other views (``fitting._start.detect_other_subject``; three or more views)."""
    landmark_offsets: bool = True
    """Learn where the detector's body landmarks sit on this person (MoSh-style): one 3D offset per fitted body
    landmark, in the frame of the joint it is attached to, shared by all frames like the betas and solved in the
    joint stage (see ``landmark_offsets_in_pcg``), with a Gaussian prior toward the model map."""
    landmark_offset_landmarks: tuple[int, ...] = tuple(range(11, 33))
    """MediaPipe body landmarks that get an offset: shoulders to toes, the hand points (17-22) included. The face
    points (0-10) are left out: the face mesh places the head, and each offset costs the joint solve three shared
    variables (solved inside the PCG, all 33: joint stage 2.31 s for the reference case, these 22: about 1.9 s, none:
    1.38 s; after it, see ``landmark_offsets_in_pcg``, 22 cost about as much as none; leaving out
    17-22 as well made the held-out views worse, 15.59 px)."""
    landmark_offsets_in_pcg: bool = False
    """Solve the offsets with the frames and betas inside each step's conjugate gradients (the exact damped
    Gauss-Newton step). False: each step solves the frames and betas, then the offsets given them (one block
    Gauss-Seidel sweep of the same damped system; the PCG iterations then carry 10 shared variables instead of 76)."""
    landmark_offset_prior: str = "zero"
    """Where the offsets' prior is centred (and the offsets start): 'zero', the model's map; or 'detector', where
    MediaPipe puts each body landmark on the model as measured through the real detector on rendered known bodies
    (``smplx_jax.landmarks.detector_gap``: hips 2.4-2.8 cm forward and 1.8-2.1 cm inward, ankles 2 cm up; the bundled
    model only, 'zero' elsewhere). Measured (benchmarks/rendered_truth.py, seven bodies): with each body fitted on
    the gap of the other six, MPJPE fell for six of them; see the README's rendered-truth section."""
    landmark_offset_sigma_m: float = 0.03
    """sigma of that prior, metres per component: offsets beyond a few centimetres need strong evidence."""
    landmark_offset_prior_weight: float = 1000.0
    """Weight of the prior's (offset / sigma)^2 over the whole sequence, in the units of the reprojection cost of one
    frame (the data's evidence grows with the frames, the prior does not). Offsets can also absorb what the pose
    prior holds back, which biases the joints: on the synthetic reference case (4 views, 100 frames, offsets truly 0)
    MPJPE is 3.3 mm without offsets, 8.9 mm at weight 100, 4.8 mm at 1000, 3.5 mm at 10000; on the shared real
    sequence's held-out views 100 and 1000 gave 15.6 px, 10000 16.6 px, no offsets 16.9 px (benchmarks/heldout.py)."""

    def __post_init__(self):
        check_record(self, {"body_confidence_threshold": (0.0, 1.0), "part_confidence_threshold": (0.0, 1.0),
                            "robust_scale_px": (1e-6, None), "start_robust_scale_mm": (1e-6, None),
                            "landmark_offset_sigma_m": (1e-9, None), "init_iterations": (1, None),
                            "iterations": (1, None), "cg_iterations": (1, None), "window": (2, None),
                            "solver_rtol": (0.0, 1.0), "landmark_offset_landmarks": (0, 32)})
        if len(self.body_keypoint_weights) != 33:
            raise ValueError(f"FitConfig.body_keypoint_weights: {len(self.body_keypoint_weights)} values, expected 33")
        if self.face_landmarks not in ("ibug", "all"):
            raise ValueError(f"FitConfig.face_landmarks: '{self.face_landmarks}', expected 'ibug' or 'all'")
        if self.landmark_offset_prior not in ("zero", "detector"):
            raise ValueError(f"FitConfig.landmark_offset_prior: '{self.landmark_offset_prior}', expected 'zero' or "
                             "'detector'")
        if self.robust_loss not in ("cauchy", "geman_mcclure", "l2"):
            raise ValueError(f"FitConfig.robust_loss: '{self.robust_loss}', expected cauchy, geman_mcclure or l2")
        if not 0 <= self.window_overlap < self.window // 2:
            raise ValueError(f"FitConfig.window_overlap: {self.window_overlap}, expected 0..{self.window // 2 - 1}")

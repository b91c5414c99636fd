"""The result of a solve as data: cameras, shapes and lines sets (their file form: :mod:`.result`).

Cameras and pixels follow :mod:`trapeze.core.base.conventions`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..camera.camera import Camera
from .project_model import RadialDistortion

@dataclass
class PhotoResult:
    K: np.ndarray  # 3x3
    R: np.ndarray  # 3x3, camera_from_world rotation
    t: np.ndarray  # 3, camera_from_world translation
    rms_px: float
    std: dict[str, float | None] = field(default_factory=dict)  # fu, fv, u0, v0, s
    group: int = 0
    position_std: list[float] | None = None  # std of the camera centre (world units)
    #: the lens distortion (radial k1, k2; std in `std` as k1, k2), None for a pinhole camera
    distortion: RadialDistortion | None = None

    @property
    def camera(self) -> Camera:
        """The photo's camera: K, R, t and its lens (a pinhole without distortion)."""
        d = self.distortion
        return Camera(self.K, self.R, self.t, *((d.k1, d.k2) if d is not None else ()))

    @property
    def position(self) -> np.ndarray:
        """The camera centre in world coordinates."""
        return self.camera.centre

    def project(self, X: np.ndarray) -> np.ndarray:
        """Pixels where the photo shows world points X (N x 3): through its lens distortion, if any."""
        return self.camera.project(X)

    def project_pinhole(self, X: np.ndarray) -> np.ndarray:
        """Pixels of world points X (N x 3) in the ideal pinhole camera K (the photo's undistorted copy)."""
        return self.camera.project_pinhole(X)


@dataclass
class ShapeResult:
    kind: str
    corners: dict[str, np.ndarray]  # label -> (3,), every corner in the kind's label order
    lengths: dict[str, float] = field(default_factory=dict)  # box a, b, c; trapezium "X1X2" ...
    angles_deg: dict[str, float] = field(default_factory=dict)
    std: dict[str, dict[str, float | None]] = field(default_factory=dict)  # "lengths"/"angles_deg"/...
    residuals_px: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)  # photo -> label -> (2,), as marked
    group: int = 0
    # trapezium similarity invariants
    r: float | None = None
    t: float | None = None
    angle_deg: float | None = None
    # a point (kind "point"): its world position and per-axis std; a face (kind "face"): planar or not
    position: np.ndarray | None = None
    position_std: list[float] | None = None
    planar: bool = False

    def points(self) -> np.ndarray:
        """The corners, n x 3, in the kind's label order."""
        return np.array(list(self.corners.values()), dtype=float)


@dataclass
class LinesResult:
    """A lines set after a solve. File form: `result.lines_to_dict`."""

    direction: np.ndarray  # unit world direction (its sign: the marks' rule)
    axis: object = None  # the project's direction: "x" | "y" | "z" | {"shape", "edge"} | None
    direction_std: np.ndarray | None = None  # per-axis std of the unit direction (0: an axis of the frame)
    vanishing_points: dict = field(default_factory=dict)  # photo -> (u, v) pixels, or None at infinity
    image_directions: dict = field(default_factory=dict)  # photo -> unit image direction, where at infinity
    line_normals: dict = field(default_factory=dict)  # photo -> n_lines x 2: each model line's unit normal
    distances_px: dict = field(default_factory=dict)  # photo -> per line, the points' signed distances
    residuals_px: dict = field(default_factory=dict)  # photo -> label "i.j" -> mark-to-line 2-vector
    rms_px: float = 0.0
    group: int = 0


@dataclass
class Result:
    photos: dict[str, PhotoResult]
    shapes: dict[str, ShapeResult]
    warnings: list[str] = field(default_factory=list)
    method: str = "linear+bundle"
    rms_px: float = 0.0
    sigma_px: float | None = None  # the marking noise the std use (see core.solving.solver.marking_sigma)
    dof: int = 0  # residual degrees of freedom: marked coordinates minus unknowns
    sigma_source: str | None = None  # "given", "prior+residuals" or "prior" (None: an older file)
    sigma_residuals_px: float | None = None  # sqrt(RSS / dof); None without redundancy
    sigma_prior_px: float | None = None  # the a-priori marking noise pooled in
    iterations: int = 0
    groups: list[dict] = field(default_factory=list)  # {"photos": [...], "shapes": [...], "frame": id}
    lines: dict[str, LinesResult] = field(default_factory=dict)  # lines set id -> its result (`lines_to_dict`)
    #: the robust mode's report (core.solving.robust.RobustReport: noise scale, lines dropped) when detected lines
    #: were solved; None otherwise (not written to the result file)
    robust: object | None = None


def describe_sigma(result) -> str:
    """One line: the residual degrees of freedom and the marking noise the std use (a Result or its dict)."""
    get = result.get if isinstance(result, dict) else lambda k: getattr(result, k, None)
    dof, sigma, source = get("dof"), get("sigma_px"), get("sigma_source")
    res, prior = get("sigma_residuals_px"), get("sigma_prior_px")
    head = f"{dof} residual dof"
    if sigma is None:
        return f"{head}, no redundancy: no marking noise estimate"
    if source == "given":
        return f"{head}, marking noise {sigma:.2g} px (given)"
    if source == "prior":
        return f"{head}, marking noise {sigma:.2g} px assumed (a-priori; the residuals cannot check it)"
    if source == "prior+residuals" and res is not None and prior is not None:
        return f"{head}, marking noise {sigma:.2g} px (residuals {res:.2g} px pooled with the a-priori {prior:.3g} px)"
    return f"{head}, marking noise {sigma:.2g} px (from the residuals)"  # files from before the a-priori noise

"""The seed's baseline: an extended Kalman filter on the same features (seed 000 §5.2).

Seed 000 fused its wall, pillar and bearing measurements with odometry in an EKF. For the side-by-side
figures of ``sextant eval localization`` (EVALUATION.md rule 7) this core runs the same feature
extraction as :class:`EstimatorCore` but filters instead of smoothing, and models what the seed
modelled: beam width yes; no motion compensation of the interlaced scans (the seed skipped it), no
range-bias estimate, no CAD-shift variables (the map's error is a floor on every measurement), far
pillars as bearings only.

The state is the pose; its covariance lives in the pose's local tangent, as gtsam's marginals do,
so the measurement Jacobians of :mod:`factors` serve the update unchanged. Each measurement passes
the same chi-square gate as in the smoother, then updates the state in turn.
"""

from __future__ import annotations

import dataclasses
import math

import gtsam
import numpy as np

from sextant.services.estimator import factors as fx
from sextant.services.estimator.core import (
    EstimatorConfig,
    EstimatorCore,
    ScanReport,
    _compose,
    _passes,
    _propagate,
    _to_local,
)
from sextant.services.estimator.laser import relative_poses
from sextant.services.estimator.mapmodel import MapModel


def ekf_config(base: EstimatorConfig | None = None) -> EstimatorConfig:
    """The seed's modelling choices on top of ``base``."""
    return dataclasses.replace(
        base or EstimatorConfig(),
        motion_compensation=False,
        range_bias=False,
        cad_shift_variables=False,
        far_pillar_ranges=False,
    )


class EkfCore(EstimatorCore):
    """Same inputs and outputs as :class:`EstimatorCore`; an EKF instead of the fixed-lag smoother."""

    def __init__(self, robot: str, model: MapModel, config: EstimatorConfig | None = None) -> None:
        super().__init__(robot, model, ekf_config(config))
        self._state: tuple[np.ndarray, np.ndarray] | None = None  # pose, local covariance

    def initialise(self, msg) -> None:
        super().initialise(msg)
        self._state = None

    def _start(self, stamp: int, factors: gtsam.NonlinearFactorGraph) -> tuple[np.ndarray, np.ndarray]:
        """The prior from the request, moved by the odometry since (as the smoother does)."""
        assert self._init is not None
        init = np.array([self._init.x_m, self._init.y_m, self._init.yaw_rad])
        if (
            len(self.odom)
            and self._init.header.stamp_ns > 0
            and abs(stamp - self._init.header.stamp_ns) < 5e9
        ):
            rel = relative_poses(
                self.odom.at(np.array([self._init.header.stamp_ns]))[0], self.odom.at(np.array([stamp]))
            )[0]
            init = _compose(init, rel)
        cov = _to_local(np.array(self._init.covariance).reshape(3, 3), init[2])
        self._graph = _NoGraph()
        self._state = (init, cov)
        return init, cov

    def _odometry(
        self, odom_now: np.ndarray, factors: gtsam.NonlinearFactorGraph
    ) -> tuple[np.ndarray, np.ndarray]:
        """Prediction: the pose moved by the odometry, the covariance grown by its noise."""
        assert self._last is not None
        _, odom_prev, pose_prev, cov_prev = self._last
        delta = relative_poses(odom_prev, odom_now[None])[0]
        pred = _compose(pose_prev, delta)
        cov = _to_local(_propagate(cov_prev, pose_prev, delta), pred[2]) + self.config.odometry_cov(delta)
        self._state = (pred, cov)
        return pred, cov

    def _measurements(self, beams, pred, pred_cov, factors) -> ScanReport:
        """Update: each gated measurement in turn, e = h(pose) - z, dx = -K e in the local tangent."""
        pose, cov = pred, pred_cov
        pos_sigma = math.sqrt(max(np.linalg.eigvalsh(pred_cov[:2, :2]).max(), 0.0))
        yaw_sigma = math.sqrt(max(pred_cov[2, 2], 0.0))
        report = ScanReport(0)
        for m in self.extractor.extract(beams, pred, pos_sigma, yaw_sigma):
            if not _passes(m, pose, cov, fx.NO_BIAS, fx.NO_SHIFT):
                report.rejected += 1
                continue
            e, H = m.error(pose)
            S = H @ cov @ H.T + m.cov
            K = cov @ H.T @ np.linalg.inv(S)
            p = gtsam.Pose2(*pose).retract(-K @ e)
            pose = np.array([p.x(), p.y(), p.theta()])
            cov = (np.eye(3) - K @ H) @ cov
            cov = 0.5 * (cov + cov.T)
            report.measurements += 1
            kind = getattr(m, "kind", type(m).__name__.replace("Measurement", "").lower())
            report.kinds[kind] = report.kinds.get(kind, 0) + 1
        self._state = (pose, cov)
        return report

    def _optimise(self, stamp: int, pred: np.ndarray, factors) -> tuple[np.ndarray, np.ndarray]:
        assert self._state is not None
        return self._state


class _NoGraph:
    """Stands in for the smoother: the EKF keeps no graph (the base class only checks it is set)."""

    key = 0

"""Object tracking in the image (ROS-free): KLT features and a RANSAC homography.

The calibration paper's centring: features are detected in an in-focus reference frame
around the object, tracked frame to frame by pyramidal Lucas–Kanade (KLT), and the
homography from the reference to the current frame is estimated by RANSAC on the tracked
correspondences; the object centre, not a feature itself, is the reference centre mapped
through it. When too few features survive, new ones are detected around the current centre
and mapped back into the reference frame through the inverse homography, so the
correspondences stay consistent and the centre is not lost.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ['HomographyTracker', 'TrackResult']


@dataclass(frozen=True)
class TrackResult:
    ok: bool
    centre: tuple[float, float]      # object centre in the current frame [px]
    inliers: int
    homography: np.ndarray | None
    reason: str = ''


def _to_u8(img: np.ndarray) -> np.ndarray:
    if img.dtype == np.uint8:
        return img
    f = img.astype(np.float32)
    lo, hi = np.percentile(f, (0.5, 99.5))
    return np.clip((f - lo) * (255.0 / max(hi - lo, 1e-6)), 0, 255).astype(np.uint8)


class HomographyTracker:
    """Tracks the object centre of a reference frame in later frames."""

    def __init__(self, reference: np.ndarray, centre: tuple[float, float], radius: float,
                 max_features: int = 100, min_inliers: int = 12, quality: float = 0.01,
                 min_distance: float = 5.0, ransac_px: float = 1.5):
        self.max_features, self.min_inliers = max_features, min_inliers
        self.quality, self.min_distance, self.ransac_px = quality, min_distance, ransac_px
        self.radius = float(radius)
        self.centre_ref = np.array(centre, dtype=np.float64)
        ref = _to_u8(reference)
        pts = self._detect(ref, self.centre_ref)
        if pts is None or len(pts) < min_inliers:
            n = 0 if pts is None else len(pts)
            raise ValueError(f'only {n} features around the object (need {min_inliers}): '
                             f'too little texture or out of focus')
        self.ref_pts = pts                   # (n, 2) in the reference frame
        self.cur_pts = pts.copy()            # the same features in the last frame
        self.prev = ref
        self.H = np.eye(3)
        self.centre = tuple(self.centre_ref)
        self.redetections = 0

    def _detect(self, img: np.ndarray, centre: np.ndarray) -> np.ndarray | None:
        mask = np.zeros(img.shape, np.uint8)
        cv2.circle(mask, (int(round(centre[0])), int(round(centre[1]))), int(self.radius), 255,
                   -1)
        pts = cv2.goodFeaturesToTrack(img, self.max_features, self.quality, self.min_distance,
                                      mask=mask, blockSize=7)
        return None if pts is None else pts.reshape(-1, 2).astype(np.float32)

    def update(self, frame: np.ndarray) -> TrackResult:
        img = _to_u8(frame)
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(self.prev, img, self.cur_pts.reshape(-1, 1, 2),
                                              None, winSize=(21, 21), maxLevel=3)
        good = st.reshape(-1).astype(bool)
        ref, cur = self.ref_pts[good], nxt.reshape(-1, 2)[good]
        if len(ref) < 4:
            return TrackResult(False, self.centre, len(ref), None, 'features lost')
        H, inl = cv2.findHomography(ref, cur, cv2.RANSAC, self.ransac_px)
        if H is None:
            return TrackResult(False, self.centre, 0, None, 'no homography')
        inl = inl.reshape(-1).astype(bool)
        n_in = int(inl.sum())
        c = H @ np.array([*self.centre_ref, 1.0])
        centre = (float(c[0] / c[2]), float(c[1] / c[2]))
        h, w = img.shape
        if n_in < self.min_inliers:
            return TrackResult(False, centre, n_in, H, f'{n_in} inliers (< {self.min_inliers})')
        if not (0 <= centre[0] < w and 0 <= centre[1] < h):
            return TrackResult(False, centre, n_in, H, 'object left the frame')
        self.H, self.centre, self.prev = H, centre, img
        self.ref_pts, self.cur_pts = ref[inl], cur[inl]
        if n_in < max(self.min_inliers * 2, self.max_features // 2):
            self._redetect(img, H)
        return TrackResult(True, centre, n_in, H)

    def _redetect(self, img: np.ndarray, H: np.ndarray) -> None:
        """New features around the current centre, mapped back into the reference frame."""
        new = self._detect(img, np.array(self.centre))
        if new is None:
            return
        back = cv2.perspectiveTransform(new.reshape(-1, 1, 2), np.linalg.inv(H)).reshape(-1, 2)
        self.ref_pts = np.vstack([self.ref_pts, back.astype(np.float32)])
        self.cur_pts = np.vstack([self.cur_pts, new])
        keep = _unique(self.cur_pts, self.min_distance / 2)
        self.ref_pts, self.cur_pts = self.ref_pts[keep][:self.max_features * 2], \
            self.cur_pts[keep][:self.max_features * 2]
        self.redetections += 1


def _unique(pts: np.ndarray, tol: float) -> np.ndarray:
    """Indices of points with no earlier point within ``tol`` pixels."""
    keep = []
    for i, p in enumerate(pts):
        if all(np.hypot(*(p - pts[j])) > tol for j in keep[-200:]):
            keep.append(i)
    return np.array(keep, dtype=int)

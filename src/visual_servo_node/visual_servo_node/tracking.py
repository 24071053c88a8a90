"""Object tracking in the image (ROS-free): KLT features and a RANSAC homography.

The calibration paper's centring: features are detected in an in-focus reference frame on
the object, tracked by pyramidal Lucas–Kanade (KLT), and the homography from the reference to
the current frame is estimated by RANSAC on the correspondences; the object centre, not a
feature itself, is the reference centre mapped through it. The SEM projects in parallel, and
between two parallel (or weak-perspective) views of a plane the homography is affine: its
last row is (0, 0, 1). So the affine homography is estimated (``cv2.estimateAffine2D``):
the two perspective terms of a general one are not in the physics, and on a small object
(20 features on a 34-px sphere) RANSAC fitted them to noise, the homography degenerated
within a few frames and the object was lost.

What keeps the tracked point on the object:

- **Features only on the object** (``object_mask``): the object's region is segmented from
  the reference frame (by intensity or by local contrast: the side of an Otsu threshold that
  the window's rim is not on, holes filled, the connected part covering the centre, grown by
  a few pixels so that its edges are in), and features are taken inside it and within
  ``radius`` of the centre. A disc alone also covers the static background, whose features
  pull the homography toward no motion.
- **No drift from chaining**: features are tracked from a keyframe, not from the previous
  frame, each frame starting from where they were last. The keyframe is the reference itself
  for as long as 60 % of its features hold, so under translation the point never drifts
  (each frame is registered against the reference). When fewer hold (the object turns and
  looks different), the current frame becomes the keyframe with new features on the object's
  warped region; their reference positions come from registering them back onto the
  reference frame (KLT from the current frame to the reference, checked forward and back and
  against the homography), and where that fails (a turned object) from the inverse
  homography.
- **The exact features first, at rest**: a feature's reference position is exact for the
  features taken on the reference and only as good as that registration for a keyframe's (a
  keyframe scanned while the object moved is sheared by the scan, and its features' positions
  on the reference can be off by a pixel). Each feature keeps its generation (0: the
  reference's, k: the k-th keyframe's). While the object stands still (its all-inlier centre
  moved less than ``STILL_PX`` since the last frame), the centre reported is that of an affine
  map fitted, among RANSAC's inliers, to the oldest generations that still count
  ``min_inliers`` features. The homography kept (for the keyframes' guesses) and the centre
  while moving stay those of every inlier: fitted to the few oldest features during the
  calibration's turns, a loaded test machine lost the object for 3 and 15 configurations,
  against none with every inlier. (A servo whose tracker had made one keyframe held the
  object 1.41 px from its target by the simulator's truth while the tracker said 0.03 px.)
- **Features renewed near the floor**: features drop out one by one as the object turns and
  never come back by themselves; with the keyframe rule alone (below 60 % of its count) the
  calibration's tracker held 12 of its 17 reference features from configuration 7 to 38, then
  lost 5 in the first frames of the next leg, where a stage taking up its play moved the
  sphere 6–7 px in a frame (7 inliers with ``min_inliers`` 8: the main job failed). So a
  tracker holding fewer than ``FEW`` × ``min_inliers`` features also takes a keyframe when one
  frame loses ``1 − SUDDEN_LOSS`` of them, and every ``REST_FRAMES`` frames at rest (a frame
  not sheared by the scan of a moving object, whose features register well) tops up with a
  keyframe while it holds fewer than ``TOP_UP`` of the reference's count and fewer than its
  keyframe had. A tracker with plenty of features is left as it was: each keyframe carries
  every feature's last position, with its noise, into a new window (a small random walk
  where there is nothing to gain). Leaving the kept features on their own keyframes in a
  top-up lost the calibration's object in 3 of 11 replays: across a turn, the current frame
  is the better window for the old features too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ['HomographyTracker', 'TrackResult', 'object_mask']

STILL_PX = 0.3        # a centre that moved less than this since the last frame: at rest [px]
REST_FRAMES = 3       # at rest, features are topped up at most once in this many frames
KEY_FRACTION = 0.6    # fewer inliers than this fraction of the keyframe's features: a new one
SUDDEN_LOSS = 0.8     # … or than this fraction of the last frame's (a sudden loss): a new one
TOP_UP = 0.9          # at rest, fewer inliers than this fraction of the reference's: top up
FEW = 3.0             # the sudden-loss and top-up rules hold below FEW × min_inliers features

KLT_WINDOW = (21, 21)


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


def _disc(shape: tuple[int, int], centre, radius: float) -> np.ndarray:
    h, w = shape
    yy, xx = np.ogrid[0:h, 0:w]
    return (xx - centre[0]) ** 2 + (yy - centre[1]) ** 2 <= radius ** 2


def object_mask(img: np.ndarray, centre, radius: float, grow: int = 3) -> tuple[np.ndarray, str]:
    """The object's region within ``radius`` of ``centre`` in a frame, and how it was found.

    Two cues, each split by Otsu's threshold in a window of 1.5 ``radius``: the smoothed
    intensity (an object brighter or darker than its background: the gold sphere on the far
    stage floor, a part on a sharp textured floor) and the local contrast, the standard
    deviation in 9-px squares (an object in focus over a background out of focus, whatever
    their mean brightness: the micro-cube's speckled face averages the floor's grey). For
    each, the background is the side most of the window's rim is on, holes are filled (a
    bright rim around a plain face is the whole face) and the region is the connected part
    covering at least half of a disc of ``radius``/4 at the centre, grown by ``grow`` pixels
    (a patch beside the centre is not the object). Of the
    two, the larger one between 2 % and 95 % of the disc is the object. Where neither is, the
    disc itself is returned (``fills the disc`` when a region covers more than 95 % of it).
    The second value says which: ``segmented (intensity)``, ``segmented (contrast)``,
    ``fills the disc`` or ``not segmented: …``.
    """
    u8 = _to_u8(img)
    h, w = u8.shape
    yy, xx = np.ogrid[0:h, 0:w]
    d2 = (xx - centre[0]) ** 2 + (yy - centre[1]) ** 2
    disc = d2 <= radius ** 2
    outer = 1.5 * radius
    window = d2 <= outer ** 2
    rim = window & (d2 > (outer - 2.0) ** 2)
    if not rim.any() or window.sum() < 16:
        return disc, 'not segmented: the window is too small'
    g = cv2.GaussianBlur(u8.astype(np.float32), (0, 0), 2.0)
    f = cv2.GaussianBlur(u8.astype(np.float32), (0, 0), 1.0)
    mean = cv2.blur(f, (9, 9))
    contrast = np.sqrt(np.maximum(cv2.blur(f * f, (9, 9)) - mean * mean, 0.0))
    core = _disc(u8.shape, centre, max(2.0, radius / 4))
    n_disc = max(int(disc.sum()), 1)
    found, fills = [], False
    for cue, values in (('intensity', g), ('contrast', contrast)):
        region = _region(values, window, rim, core, grow)
        if region is None:
            continue
        frac = (region & disc).sum() / n_disc
        if frac > 0.95:
            fills = True
        elif frac >= 0.02:
            found.append((frac, cue, region & disc))
    if found:
        _, cue, mask = max(found, key=lambda x: x[0])
        return mask, f'segmented ({cue})'
    if fills:
        return disc, 'fills the disc'
    return disc, 'not segmented: no object region at the centre'


def _region(values: np.ndarray, window, rim, core, grow: int) -> np.ndarray | None:
    """One cue of ``object_mask``: the region at the centre on the side of Otsu's threshold
    that the rim is not on, holes filled, grown; None when there is none."""
    v = values[window]
    lo, hi = float(v.min()), float(v.max())
    if hi - lo < 1e-6:
        return None
    scaled = np.clip((values - lo) * (255.0 / (hi - lo)), 0, 255).astype(np.uint8)
    t, _ = cv2.threshold(scaled[window].reshape(-1, 1), 0, 255,
                         cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    above = scaled > t
    fg = (~above if np.mean(above[rim]) > 0.5 else above) & window
    # holes: background parts that do not reach the rim or the outside of the window
    _, lab = cv2.connectedComponents((~fg).astype(np.uint8), connectivity=4)
    open_labels = np.unique(lab[(rim & ~fg) | ~window])
    filled = fg | ((~fg) & ~np.isin(lab, open_labels))
    _, comp = cv2.connectedComponents(filled.astype(np.uint8), connectivity=8)
    at_centre = comp[core & (comp > 0)]
    if at_centre.size == 0:
        return None
    label = np.bincount(at_centre).argmax()
    if np.count_nonzero(at_centre == label) < 0.5 * np.count_nonzero(core):
        return None           # the centre is not on it: a patch beside the object
    obj = (comp == label).astype(np.uint8)
    if grow > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow + 1, 2 * grow + 1))
        obj = cv2.dilate(obj, k)
    return obj > 0


class HomographyTracker:
    """Tracks the object centre of a reference frame in later frames."""

    def __init__(self, reference: np.ndarray, centre: tuple[float, float], radius: float,
                 max_features: int = 100, min_inliers: int = 12, quality: float = 0.01,
                 min_distance: float = 5.0, ransac_px: float = 1.5, segment: bool = True):
        self.max_features, self.min_inliers = max_features, min_inliers
        self.quality, self.min_distance, self.ransac_px = quality, min_distance, ransac_px
        self.radius = float(radius)
        self.centre_ref = np.array(centre, dtype=np.float64)
        ref = _to_u8(reference)
        if segment:
            self.mask, self.segmentation = object_mask(ref, self.centre_ref, self.radius)
        else:
            self.mask = _disc(ref.shape, self.centre_ref, self.radius)
            self.segmentation = 'disc'
        pts = self._detect(ref, self.mask)
        n_seg = 0 if pts is None else len(pts)
        if n_seg < 2 * min_inliers and self.min_distance > 3.0:
            # a region too small for features to spare (the sphere alone at ×4000, 256²: 13
            # for 12 inliers, and lost now and then in a leg's blur): closer features, 25 there
            self.min_distance = 3.0
            denser = self._detect(ref, self.mask)
            if denser is not None and len(denser) > n_seg:
                pts = denser
        if pts is None or len(pts) < min_inliers:
            n = 0 if pts is None else len(pts)
            raise ValueError(f'only {n} features on the object (need {min_inliers}): '
                             f'too little texture or out of focus')
        self.reference = ref
        self.key = ref                       # the keyframe features are tracked from
        self.key_pts = pts                   # (n, 2) their positions in the keyframe
        self.ref_pts = pts.copy()            # … and in the reference frame
        self.gen = np.zeros(len(pts), int)   # … and the keyframe that took each (0: reference)
        self._centre_all: tuple[float, float] | None = None   # the last all-inlier centre
        self.cur_pts = pts.copy()            # … and in the last frame
        self.H = np.eye(3)
        self.centre = tuple(self.centre_ref)
        self.key_count = len(pts)            # features the keyframe started with
        self.ref_count = len(pts)            # … and the reference
        self.still_frames = 0                # consecutive frames at rest
        self.top_ups = 0                     # keyframes taken at rest to top up features
        self.redetections = 0                # keyframes after the reference
        self.registered = 0                  # of their features, placed on the reference

    @property
    def on_reference(self) -> bool:
        """Whether the features are still tracked from the reference frame itself."""
        return self.key is self.reference

    def _detect(self, img: np.ndarray, mask: np.ndarray) -> np.ndarray | None:
        pts = cv2.goodFeaturesToTrack(img, self.max_features, self.quality, self.min_distance,
                                      mask=mask.astype(np.uint8) * 255, blockSize=7)
        return None if pts is None else pts.reshape(-1, 2).astype(np.float32)

    def update(self, frame: np.ndarray) -> TrackResult:
        img = _to_u8(frame)
        if img.shape != self.key.shape:
            return TrackResult(False, self.centre, 0, None,
                               f'the frame size changed from {self.key.shape[1]}×'
                               f'{self.key.shape[0]} to {img.shape[1]}×{img.shape[0]}')
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(
            self.key, img, self.key_pts.reshape(-1, 1, 2), self.cur_pts.reshape(-1, 1, 2).copy(),
            winSize=KLT_WINDOW, maxLevel=3, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        nxt = nxt.reshape(-1, 2)
        good = st.reshape(-1).astype(bool) & np.all(np.isfinite(nxt), axis=1)
        if good.sum() < 4:
            return TrackResult(False, self.centre, int(good.sum()), None, 'features lost')
        A, inl = cv2.estimateAffine2D(self.ref_pts[good], nxt[good], method=cv2.RANSAC,
                                      ransacReprojThreshold=self.ransac_px)
        if A is None or not np.all(np.isfinite(A)):
            return TrackResult(False, self.centre, 0, None, 'no homography')
        H = np.vstack([A, [0.0, 0.0, 1.0]])
        keep = np.zeros(len(nxt), bool)
        keep[np.flatnonzero(good)[inl.reshape(-1).astype(bool)]] = True
        n_in = int(keep.sum())
        c = H @ np.array([*self.centre_ref, 1.0])
        centre = (float(c[0] / c[2]), float(c[1] / c[2]))
        h, w = img.shape
        if n_in < self.min_inliers:
            return TrackResult(False, centre, n_in, H, f'{n_in} inliers (< {self.min_inliers})')
        if not (0 <= centre[0] < w and 0 <= centre[1] < h):
            return TrackResult(False, centre, n_in, H, 'object left the frame')
        still = self._centre_all is not None and \
            math.hypot(centre[0] - self._centre_all[0], centre[1] - self._centre_all[1]) < STILL_PX
        self._centre_all = centre
        self.still_frames = self.still_frames + 1 if still else 0
        self.H, self.centre = H, centre
        exact = self._oldest(keep) if still else None
        if exact is not None:
            A2, _ = cv2.estimateAffine2D(self.ref_pts[exact], nxt[exact], method=cv2.RANSAC,
                                         ransacReprojThreshold=self.ransac_px)
            if A2 is not None and np.all(np.isfinite(A2)):
                c = A2 @ np.array([*self.centre_ref, 1.0])
                if 0 <= c[0] < w and 0 <= c[1] < h:
                    self.centre = (float(c[0]), float(c[1]))
        had = len(self.key_pts)
        self.key_pts, self.ref_pts, self.cur_pts = (self.key_pts[keep], self.ref_pts[keep],
                                                    nxt[keep])
        self.gen = self.gen[keep]
        few = n_in < FEW * self.min_inliers
        if n_in < max(1.5 * self.min_inliers, KEY_FRACTION * self.key_count,
                      SUDDEN_LOSS * had if few else 0.0):
            self._new_keyframe(img, H)
        elif (few and self.still_frames and self.still_frames % REST_FRAMES == 0
              and n_in < self.key_count and n_in < TOP_UP * self.ref_count):
            self.top_ups += int(self._new_keyframe(img, H))
        return TrackResult(True, self.centre, n_in, H)

    def _oldest(self, keep: np.ndarray) -> np.ndarray | None:
        """Of the inliers ``keep``, those of the oldest generations that number
        ``min_inliers`` at least; None when that is all of them (nothing to refit)."""
        gens = self.gen[keep]
        for g in np.unique(gens):
            chosen = keep & (self.gen <= g)
            if chosen.sum() >= self.min_inliers:
                return chosen if chosen.sum() < keep.sum() else None
        return None

    def _new_keyframe(self, img: np.ndarray, H: np.ndarray) -> bool:
        """The current frame becomes the keyframe: new features on the object's region as it
        is now (the reference mask through H), placed on the reference frame by KLT where
        that holds (forward and back within 0.5 px), else through the inverse homography.
        False (nothing changed) when the region gives no new features."""
        h, w = img.shape
        region = cv2.warpPerspective(self.mask.astype(np.uint8), H, (w, h),
                                     flags=cv2.INTER_NEAREST) > 0
        for p in self.cur_pts:                          # not on top of the features kept
            cv2.circle(region.view(np.uint8), (int(p[0]), int(p[1])),
                       int(self.min_distance), 0, -1)
        new = self._detect(img, region)
        if new is None:
            return False
        guess = cv2.perspectiveTransform(new.reshape(-1, 1, 2).astype(np.float64),
                                         np.linalg.inv(H)).reshape(-1, 2).astype(np.float32)
        back, st, _ = cv2.calcOpticalFlowPyrLK(
            img, self.reference, new.reshape(-1, 1, 2), guess.reshape(-1, 1, 2).copy(),
            winSize=KLT_WINDOW, maxLevel=1, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        again, st2, _ = cv2.calcOpticalFlowPyrLK(
            self.reference, img, back, new.reshape(-1, 1, 2).copy(), winSize=KLT_WINDOW,
            maxLevel=1, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        back, again = back.reshape(-1, 2), again.reshape(-1, 2)
        # Registered where KLT holds both ways and agrees with the homography (within the
        # RANSAC threshold): under translation that only removes H's error; an object that
        # turned looks different on the reference, where KLT may land elsewhere, and a
        # position that no longer fits H would leave the features without a consensus.
        ok = (st.reshape(-1).astype(bool) & st2.reshape(-1).astype(bool)
              & (np.hypot(*(again - new).T) < 0.5)
              & (np.hypot(*(back - guess).T) < self.ransac_px))
        ref_new = np.where(ok[:, None], back, guess).astype(np.float32)
        self.registered += int(ok.sum())
        self.key = img
        self.key_pts = np.vstack([self.cur_pts, new]).astype(np.float32)
        self.ref_pts = np.vstack([self.ref_pts, ref_new]).astype(np.float32)
        self.cur_pts = self.key_pts.copy()
        self.key_count = len(self.key_pts)
        self.redetections += 1
        self.gen = np.concatenate([self.gen, np.full(len(new), self.redetections)])
        return True

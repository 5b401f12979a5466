"""``HandObjectSDFDataset``: a PyTorch map-style dataset over sdfprep shards.

Each item is one image with 2 x (n_pos + n_neg) SDF points in the AlignSDF network space
and the model's targets. The conventions, with the reference's defaults, are documented in
``docs/train.md``; in short (``S`` = dataset scale factor, ``r`` = the sample's
``norm_radius`` in metres, ``R`` = the augmentation rotation, identity without it)::

    xyz_net = R @ p_wrist * S / 2            # p_wrist: stored wrist-frame metres
    sdf_net = sdf_m * S / 2                  # sdf_hand and sdf_obj
    far-point filter: keep |sdf_hand| < 2 r and |sdf_obj| < 2 r   (2 normalised units)
    label = coarse part, -1 where |sdf_hand| > 0.05 r             (0.05 normalised units)
            and -1 for every object-block point

Draws are contiguous windows of the pre-shuffled blocks: each block is cut into windows of
``n`` rows from its start and one is picked (two slices at most per block, no fancy
indexing; a default window is exactly one HDF5 chunk), deterministic given
``(seed, epoch, index)``. Files open lazily per process;
the dataset pickles without handles, so it works with DataLoader workers under fork and spawn
and with ``DistributedSampler``.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from .._optional import require
from ..errors import ConfigError, DatasetError
from ..store import ShardReader, cyclic_window, resolve_source
from .augment import left_multiply_z, rotate_image, rotation_z

torch = require("torch")

log = logging.getLogger(__name__)

#: Default augmentation range per dataset (degrees), as in the paper.
DEFAULT_ROTATION_DEG = {"obman": 45.0, "dexycb": 15.0}
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class HandObjectSDFDataset(torch.utils.data.Dataset):
    """Images, SDF points and hand/object targets of an sdfprep build, for training.

    Parameters
    ----------
    source : path or sequence of paths
        A build output directory (kept samples in manifest order) or shard file(s).
    n_pos, n_neg : int
        Points drawn from the positive and the negative block of each mesh (hand and object):
        the reference's 500 + 500 per mesh. A block with fewer (filtered) rows than asked is
        repeated cyclically (a draw with replacement).
    scale_from : path, optional
        Another build (the train split's) whose scale factor to use: a test split must be
        normalised with its train split's factor.
    scale_factor : float, optional
        Dataset scale factor ``S``. Default: the build's ``scale_factors.json`` (use the train
        split's value for evaluation too). Pass 7.018621123357809 (ObMan) or
        6.205380387894951 (DexYCB) to match AlignSDF's hard-coded values.
    augment : bool
        Random in-plane rotation about the optical axis (training). False for evaluation.
    rotation_deg : float, optional
        Half-range of the uniform rotation angle, degrees. Default 45 (ObMan), 15 (DexYCB).
    far_filter : float or None
        Keep only points with ``|sdf_hand|`` and ``|sdf_obj|`` below this many normalised
        units (``far_filter * norm_radius`` metres); the reference's 2.0. None: no filter.
    label_clamp : float or None
        Hand-part label -1 where ``|sdf_hand| > label_clamp`` normalised units (reference:
        0.05, i.e. ``0.05 * norm_radius`` metres). None: no clamping.
    object_labels : {"ignore", "nearest"}
        Labels of object-block points: -1 everywhere (the reference) or the coarse part of the
        nearest hand triangle, clamped like the hand block.
    image : bool
        Decode and return the embedded image.
    normalize : bool or (mean, std)
        Image normalisation: True = ImageNet mean/std, False = plain [0, 1], or explicit
        per-channel tuples.
    seed : int
        Seed of all random draws: an item depends only on ``(seed, epoch, index)``.
    hdf5_locking : bool or None
        ``h5py.File(locking=...)``; ``False`` for read-only use on NFS/Lustre.
    return_indices : bool
        Also return, per point, its row within its block (``hand_index``, ``obj_index``).
    """

    def __init__(self, source, *, n_pos: int = 500, n_neg: int = 500,
                 scale_factor: float | None = None, scale_from=None, augment: bool = True,
                 rotation_deg: float | None = None, far_filter: float | None = 2.0,
                 label_clamp: float | None = 0.05, object_labels: str = "ignore",
                 image: bool = True, normalize=True, seed: int = 0,
                 hdf5_locking: bool | None = None, return_indices: bool = False):
        if n_pos < 1 or n_neg < 1:
            raise ConfigError(f"n_pos and n_neg must be >= 1, got {n_pos}, {n_neg}")
        if object_labels not in ("ignore", "nearest"):
            raise ConfigError(f"object_labels must be 'ignore' or 'nearest', got "
                              f"{object_labels!r}")
        if far_filter is not None and not far_filter > 0:
            raise ConfigError(f"far_filter must be > 0 or None, got {far_filter}")
        self.index = resolve_source(source)
        if len(self.index) == 0:
            raise DatasetError(f"{source}: no kept samples")
        if scale_from is not None:
            if scale_factor is not None:
                raise ConfigError("give scale_factor or scale_from, not both")
            from ..store import scale_factor_of

            scale_factor = scale_factor_of(scale_from)
        if scale_factor is None:
            scale_factor = self.index.scale_factor
            if scale_factor is None:
                raise ConfigError(f"{source}: no scale_factors.json found next to the shards; "
                                  "pass scale_factor= (the train build's value)")
        if not scale_factor > 0:
            raise ConfigError(f"scale_factor must be > 0, got {scale_factor}")
        self.scale_factor = float(scale_factor)
        self.n_pos, self.n_neg = int(n_pos), int(n_neg)
        self.augment = bool(augment)
        if rotation_deg is None:
            rotation_deg = DEFAULT_ROTATION_DEG.get(self.index.dataset, 45.0)
        self.rotation_deg = float(rotation_deg)
        self.far_filter = far_filter
        self.label_clamp = label_clamp
        self.object_labels = object_labels
        self.image = bool(image)
        if normalize is True:
            normalize = (IMAGENET_MEAN, IMAGENET_STD)
        if normalize is False:
            normalize = ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
        mean = np.asarray(normalize[0], np.float64).reshape(3, 1, 1)
        std = np.asarray(normalize[1], np.float64).reshape(3, 1, 1)
        if mean.size != 3 or std.size != 3 or not (std > 0).all():
            raise ConfigError(f"normalize must be True, False or (mean[3], std[3]), got "
                              f"{normalize!r}")
        #: image = uint8 * _img_scale + _img_bias == (uint8 / 255 - mean) / std
        self._img_scale = (1.0 / (255.0 * std)).astype(np.float32)
        self._img_bias = (-mean / std).astype(np.float32)
        self.seed = int(seed)
        self.epoch = 0
        self.return_indices = bool(return_indices)
        self.reader = ShardReader(self.index.shard_paths, locking=hdf5_locking)

    # ------------------------------------------------------------------ basics
    def __len__(self) -> int:
        return len(self.index)

    @property
    def dataset_name(self) -> str:
        return self.index.dataset

    @property
    def sample_ids(self) -> tuple:
        return self.index.sample_id

    def set_epoch(self, epoch: int) -> None:
        """Select the epoch's draws (call before creating the DataLoader iterator; with
        ``persistent_workers=True`` use :class:`EpochSampler` instead, which sends the epoch
        with each index)."""
        self.epoch = int(epoch)

    def draws(self, index: int, epoch: int | None = None) -> tuple[float, np.ndarray]:
        """The random numbers of item ``index`` in ``epoch`` (default: the current epoch).

        Returns ``(u, words)``: ``u`` uniform in [-1, 1) (the augmentation angle is
        ``u * rotation_deg``) and four uint64 words, one per block, whose remainder modulo
        the block's number of windows picks its window (bias < windows / 2**64). They are a
        pure function of ``(seed, epoch, index)`` (NumPy's SeedSequence hash), so any worker
        in any process draws the same item. One hash costs about half of what a seeded
        Generator and its draws did (measured per item).
        """
        e = self.epoch if epoch is None else int(epoch)
        words = np.random.SeedSequence([self.seed, e, int(index), 0x5DF]).generate_state(
            5, np.uint64)
        u = float(words[0] >> np.uint64(11)) * (2.0 / 2 ** 53) - 1.0
        return u, words[1:]

    def close(self) -> None:
        """Close this process's open shard files (they reopen on the next read)."""
        self.reader.close()

    # ------------------------------------------------------------------ draws
    def _draw_block(self, k: int, start: int, stop: int, n: int, radius: float,
                    offset: int, labels: bool, what: str):
        """``n`` rows of block ``[start, stop)``: a cyclic window from ``offset``, far-filtered.

        Rows are taken in the block's (pre-shuffled) order from ``offset``, skipping rows the
        far-point filter drops, until ``n`` are kept or the block is used up; if fewer than
        ``n`` remain they are repeated cyclically.

        Returns (points (n, 5) float32, labels (n, 3) uint8 or None, index (n,) int64 rows
        relative to ``start``, or None unless ``return_indices``).
        """
        m = stop - start
        if m <= 0:
            raise DatasetError(f"{self.reader.paths[k]}: {what} block is empty")
        limit = None if self.far_filter is None else self.far_filter * radius
        want = min(n, m)
        p, lab = cyclic_window(self.reader, k, start, stop, offset, want, labels)
        if want == n and self._all_kept(p, limit):
            # The common case: the first window is entirely finite and inside the filter.
            idx = (offset + np.arange(n, dtype=np.int64)) % m if self.return_indices else None
            return p, lab, idx
        pts, labs, idxs = [], [], []
        kept, used = 0, 0
        while True:
            ok = np.isfinite(p).all(axis=1)
            if limit is not None:
                ok &= (np.abs(p[:, 3]) < limit) & (np.abs(p[:, 4]) < limit)
            idx = (offset + used + np.arange(len(p), dtype=np.int64)) % m
            used += len(p)
            if not ok.all():
                p, idx = p[ok], idx[ok]
                lab = lab[ok] if lab is not None else None
            pts.append(p)
            idxs.append(idx)
            if lab is not None:
                labs.append(lab)
            kept += len(p)
            if kept >= n or used >= m:
                break
            take = min(max(2 * (n - kept), 64), m - used)
            p, lab = cyclic_window(self.reader, k, start, stop, (offset + used) % m, take,
                                   labels)
        p = np.concatenate(pts)
        idx = np.concatenate(idxs)
        lab = np.concatenate(labs) if labels else None
        if len(p) == 0:
            raise DatasetError(f"{self.reader.paths[k]}: every point of the {what} block is "
                               "dropped by the far-point filter")
        if len(p) > n:
            p, idx = p[:n], idx[:n]
            lab = lab[:n] if labels else None
        elif len(p) < n:  # too few rows: repeat (with replacement)
            rep = np.arange(n) % len(p)
            p, idx = p[rep], idx[rep]
            lab = lab[rep] if labels else None
        return p, lab, (idx if self.return_indices else None)

    @staticmethod
    def _all_kept(p: np.ndarray, limit: float | None) -> bool:
        """Every row finite and (with a limit) ``|sdf_hand|, |sdf_obj| < limit``: three
        reductions instead of a per-row mask (NaN/inf make the sum or the bounds fail)."""
        if not np.isfinite(p.sum()):
            return False
        if limit is None:
            return True
        sdf = p[:, 3:]
        return bool(sdf.max() < limit and sdf.min() > -limit)

    # ------------------------------------------------------------------ item
    def __getitem__(self, index):
        """One sample. ``index`` is an int, or ``(epoch, index)`` (from :class:`EpochSampler`).

        Returns
        -------
        dict
            ``image`` (3, H, W) float32 (normalised; absent with ``image=False``);
            ``hand_points``, ``obj_points`` (n_pos + n_neg, 5) float32: positives then
            negatives of the hand / object block, columns x, y, z, sdf_hand, sdf_obj in
            network units (wrist frame, rotated, ``* S / 2``);
            ``hand_labels``, ``obj_labels`` (n_pos + n_neg,) int64 coarse part or -1;
            ``joints_wrist`` (21, 3) float32 metres; ``joints_net`` (21, 3) ``* S / 2``;
            ``joints_cam`` (21, 3) metres, camera frame; ``mano_pose`` (48,) float32
            axis-angle (global rotation first, rotated); ``mano_betas`` (10,);
            ``object_translation_wrist`` (3,) metres, ``object_translation_net`` (3,);
            ``object_rotation`` (3, 3); ``camera_intrinsics`` (3, 3) pixels; ``wrist_cam``
            (3,) metres, camera frame; ``rotation`` (3, 3) the augmentation ``R``;
            ``angle`` () radians; ``norm_radius`` () metres; ``scale_factor`` ();
            ``index`` () int64; ``sample_id`` str. With ``return_indices``: ``hand_index``,
            ``obj_index`` (n_pos + n_neg,) int64 row within the block.
        """
        epoch = None
        if isinstance(index, (tuple, list)):
            epoch, index = index
        index = int(index)
        if not 0 <= index < len(self):
            raise IndexError(index)
        u, words = self.draws(index, epoch)
        k, row = int(self.index.shard[index]), int(self.index.row[index])
        meta = self.reader.meta(k)
        ranges = meta["block_rows"][self.reader.check_row(k, row)].tolist()
        radius = float(meta["norm_radius"][row])
        # u is drawn always: the windows do not depend on augment
        angle = u * math.radians(self.rotation_deg) if self.augment else 0.0
        R = rotation_z(angle)
        S2 = self.scale_factor / 2.0
        # wrist-frame metres -> network units, in float32: x_net = x @ (R^T S/2)
        to_net = (R.T * S2).astype(np.float32)
        obj_lab = self.object_labels == "nearest"
        clamp = None if self.label_clamp is None else self.label_clamp * radius

        out = {}
        for mesh, b0, want_lab in (("hand", 0, True), ("obj", 2, obj_lab)):
            total = self.n_pos + self.n_neg
            net = np.empty((total, 5), np.float32)
            lab = np.full(total, -1, np.int64)
            index_parts = []
            at = 0
            for j, n in ((b0, self.n_pos), (b0 + 1, self.n_neg)):
                start, stop = ranges[j]
                # The block is cut into consecutive windows of n rows from its start (the
                # last wraps around to the start) and one is picked. Blocks start on chunk
                # boundaries and the chunks hold 500 rows, so a default window is one chunk.
                windows = max(-(-(stop - start) // n), 1)
                offset = int(words[j] % np.uint64(windows)) * n
                p, blk_lab, idx = self._draw_block(
                    k, start, stop, n, radius, offset, want_lab,
                    f"{mesh}_{'pos' if j == b0 else 'neg'}")
                np.matmul(p[:, :3], to_net, out=net[at:at + n, :3])
                np.multiply(p[:, 3:], np.float32(S2), out=net[at:at + n, 3:])
                if want_lab:
                    # coarse part; -1 beyond the clamp (|sdf_hand| > label_clamp r)
                    lab[at:at + n] = blk_lab[:, 0]
                    if clamp is not None:
                        lab[at:at + n][np.abs(p[:, 3]) > clamp] = -1
                index_parts.append(idx)
                at += n
            out[f"{mesh}_points"] = torch.from_numpy(net)
            out[f"{mesh}_labels"] = torch.from_numpy(lab)
            if self.return_indices:
                out[f"{mesh}_index"] = torch.from_numpy(np.concatenate(index_parts))

        K = meta["camera_intrinsics"][row].astype(np.float64)
        if self.image:
            out["image"] = self._image(k, row, K, R, angle)
        # Every rotated 3-vector target in one product: joints (wrist, camera), wrist,
        # object translation.
        vec = np.concatenate([meta["joints_wrist"][row], meta["joints_cam"][row],
                              meta["wrist_cam"][row][None],
                              meta["object_translation_wrist"][row][None]]
                             ).astype(np.float64) @ R.T
        jw, jc, wrist, t = vec[:21], vec[21:42], vec[42], vec[43]
        pose = meta["mano_pose"][row].astype(np.float64)
        if angle:
            pose = pose.copy()
            pose[:3] = left_multiply_z(angle, pose[:3])
        f32 = _f32_tensor
        out.update({
            "joints_wrist": f32(jw), "joints_net": f32(jw * S2), "joints_cam": f32(jc),
            "mano_pose": f32(pose), "mano_betas": f32(meta["mano_betas"][row]),
            "object_translation_wrist": f32(t), "object_translation_net": f32(t * S2),
            "object_rotation": f32(R @ meta["object_rotation"][row].astype(np.float64)),
            "camera_intrinsics": f32(K), "wrist_cam": f32(wrist), "rotation": f32(R),
            "angle": f32(angle), "norm_radius": f32(radius),
            "scale_factor": f32(self.scale_factor),
            "index": torch.from_numpy(np.asarray(index, np.int64)),
            "sample_id": self.index.sample_id[index],
        })
        return out

    def _image(self, k, row, K, R, angle):
        from .._images import decode_image

        data = self.reader.payload(k, "images", row)
        if not data:
            raise DatasetError(f"{self.reader.paths[k]}: sample row {row} has no embedded "
                               "image (built with --no-images?); use image=False")
        im = decode_image(data, f"{self.reader.paths[k]}: sample row {row}",
                          what="embedded image")
        if angle:
            im = rotate_image(im, K, R)
        a = np.asarray(im)
        x = np.ascontiguousarray(a.transpose(2, 0, 1)) * self._img_scale + self._img_bias
        return torch.from_numpy(x)


def _f32_tensor(a):
    """A float32 tensor of ``a`` (a copy; ``torch.from_numpy`` is ~5x cheaper than
    ``torch.tensor`` for the small targets)."""
    return torch.from_numpy(np.array(a, np.float32))


class EpochSampler(torch.utils.data.Sampler):
    """Wrap a sampler so each index travels with the epoch: yields ``(epoch, index)``.

    Use it with ``persistent_workers=True`` (the workers' dataset copies never see
    :meth:`HandObjectSDFDataset.set_epoch`). :meth:`set_epoch` forwards to the wrapped
    sampler when it has one (``DistributedSampler``).
    """

    def __init__(self, sampler, epoch: int = 0):
        self.sampler = sampler
        self.epoch = int(epoch)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)
        if hasattr(self.sampler, "set_epoch"):
            self.sampler.set_epoch(epoch)

    def __iter__(self):
        e = self.epoch
        return ((e, int(i)) for i in self.sampler)

    def __len__(self):
        return len(self.sampler)


def sdf_l1_loss(pred, target, clamp: float | None = 0.05):
    """The reference's SDF loss: mean L1 between predictions and targets, both clamped to
    ``[-clamp, clamp]`` (network units; 0.05 = 0.05 * 2 / S metres). ``clamp=None``: plain L1.

    Parameters
    ----------
    pred, target : tensors of the same shape (network units)
    """
    if clamp is not None:
        pred = torch.clamp(pred, -clamp, clamp)
        target = torch.clamp(target, -clamp, clamp)
    return torch.mean(torch.abs(pred - target))

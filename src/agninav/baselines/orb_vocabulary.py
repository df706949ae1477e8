"""An ORB vocabulary for ORB-SLAM3, in DBoW2's text format, built from the project's own renders.

ORB-SLAM3 needs a bag-of-words vocabulary (``ORBvoc.txt``, 139 MB, k = 10, L = 6, trained by its authors
on the Bovisa data set). ``pyorbslam3`` downloads it at run time, which is not possible here, so a user
may give the upstream file through the environment variable ``PYORBSLAM3_VOCAB`` (:func:`vocabulary_path`
uses it when it is set), and otherwise this module builds one: a hierarchical k-majority tree over ORB
descriptors extracted with OpenCV (the ORB-SLAM3 settings: 1000 features, scale 1.2, 8 levels) from MuJoCo
renders of training scenes (seeds below 2**31, :data:`agninav.evaluate.routes.HELD_OUT_SEED_BASE`).

**Ours is less capable than the upstream vocabulary.** It is far smaller (k**L words, by default
10**4 against 10**6), trained on a few hundred synthetic views of procedural scenes, and its tree is
shallow: ORB-SLAM3 groups features for matching at 4 levels above the leaves (``transform(..., 4)`` in
``Frame::ComputeBoW``), which for L <= 4 is the root, so its bag-of-words matching degrades to matching
every feature against every other (slower, not wrong), and place recognition (relocalisation, loop
closure) discriminates less. Frame-to-frame tracking and monocular initialisation do not use the
vocabulary. For anything beyond this project's synthetic scenes, use the upstream file.

The file format and the algorithm follow ORB-SLAM3's copy of DBoW2, read in
``UZ-SLAMLab/ORB_SLAM3: Thirdparty/DBoW2/DBoW2/TemplatedVocabulary.h`` (``loadFromTextFile``,
``saveToTextFile``, ``HKmeansStep``, ``initiateClustersKMpp``, ``setNodeWeights``, ``transform``) and
``Thirdparty/DBoW2/DBoW2/FORB.cpp`` (``meanValue``, ``distance``); no code is copied:

- line 1: ``k L scoring weighting`` (the loader accepts 0 <= k <= 20, 1 <= L <= 10, scoring 0-5,
  weighting 0-3; ORBvoc.txt has scoring L1_NORM = 0 and weighting TF_IDF = 0);
- then one line per node except the root, parents before children (the loader appends each node to its
  parent's children, so the parent must exist): ``parent_id is_leaf d0 ... d31 weight`` with node ids
  counted from 1 in file order, the 32 descriptor bytes as integers and the word's idf weight
  (ln(N_images / N_images containing it); 0 for inner nodes).
- The loader reads lines until end of file and turns an empty last line into a spurious child of the
  root with an uninitialised descriptor, so the file is written without a trailing newline.

Clustering is k-means with k-majority means on binary descriptors under the Hamming distance, seeded with
kmeans++ (probability proportional to the distance, as DBoW2 does), iterated until no assignment changes
(or ``max_iterations``); a node with at most k descriptors gets one child per descriptor, a node with one
descriptor is a leaf; children of a node are created together and the tree is grown depth first, so node
ids follow DBoW2's order. Unlike DBoW2, a cluster that loses all its descriptors during the iterations is
dropped instead of becoming an empty node.
"""

from __future__ import annotations

import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from agninav.atomic import atomic_output
from agninav.errors import ConfigError, InputError

log = logging.getLogger(__name__)

DESCRIPTOR_BYTES = 32
"""ORB descriptors are 256 bits."""
SCORING_L1_NORM = 0
WEIGHTING_TF_IDF = 0
VOCAB_ENV = "PYORBSLAM3_VOCAB"
"""Environment variable naming an existing vocabulary file (e.g. the upstream ``ORBvoc.txt``)."""
MAX_TRAINING_SEED = 2**31
"""Training scenes have seeds below this (trial scenes start here, :mod:`agninav.evaluate.routes`)."""
_POPCOUNT = np.array([bin(i).count("1") for i in range(256)], np.uint8)


@dataclass(frozen=True)
class VocabularyConfig:
    """How to build a vocabulary from renders of training scenes (:func:`build_from_renders`)."""

    k: int = 10
    """Branching factor, 2-20 (DBoW2's loader refuses more than 20)."""
    levels: int = 4
    """Depth L of the tree, 1-10; the vocabulary has at most k**L words."""
    scenes: int = 12
    """Training scenes rendered (seeds drawn below 2**31 from ``seed``)."""
    views_per_scene: int = 16
    """Random views rendered in each scene."""
    width: int = 640
    """Render width, pixels."""
    height: int = 480
    """Render height, pixels."""
    hfov_deg: float = 80.0
    """Horizontal field of view of the render camera, degrees."""
    camera_height_m: float = 0.42
    """Height of the render camera above the floor, metres (DMR1's)."""
    n_features: int = 1000
    """ORB features per image (ORB-SLAM3's ``ORBextractor.nFeatures``)."""
    scale_factor: float = 1.2
    """ORB pyramid scale (``ORBextractor.scaleFactor``)."""
    n_levels: int = 8
    """ORB pyramid levels (``ORBextractor.nLevels``)."""
    fast_threshold: int = 7
    """FAST threshold of OpenCV's ORB. ORB-SLAM3 detects with ``iniThFAST`` = 20 and falls back to
    ``minThFAST`` = 7 in cells without corners; OpenCV has one threshold, and the weak contrast of the
    renders (20 finds ~200 corners in a 640x480 view, 7 the full 1000) calls for the lower one."""
    max_iterations: int = 30
    """Cap on the k-means iterations at each node (DBoW2 iterates until no assignment changes)."""
    seed: int = 0
    """Seed of the scenes, the views and the clustering."""

    def __post_init__(self) -> None:
        checks = (
            ("k", 2 <= self.k <= 20, "must be in [2, 20] (DBoW2's text loader refuses k > 20)"),
            ("levels", 1 <= self.levels <= 10, "must be in [1, 10] (DBoW2's text loader refuses L > 10)"),
            ("scenes", self.scenes >= 1, "must be >= 1"),
            ("views_per_scene", self.views_per_scene >= 1, "must be >= 1"),
            ("width", self.width >= 64, "must be >= 64 pixels"),
            ("height", self.height >= 64, "must be >= 64 pixels"),
            ("hfov_deg", 10.0 <= self.hfov_deg <= 170.0, "must be in [10, 170] degrees"),
            ("camera_height_m", 0.1 <= self.camera_height_m <= 2.0, "must be in [0.1, 2.0] m"),
            ("n_features", self.n_features >= 10, "must be >= 10"),
            ("scale_factor", self.scale_factor > 1.0, "must be > 1"),
            ("n_levels", self.n_levels >= 1, "must be >= 1"),
            ("fast_threshold", 1 <= self.fast_threshold <= 255, "must be in [1, 255]"),
            ("max_iterations", self.max_iterations >= 1, "must be >= 1"),
        )
        for name, ok, requirement in checks:
            if not ok:
                raise ConfigError(f"VocabularyConfig.{name} = {getattr(self, name)!r}: {requirement}")


@dataclass(frozen=True)
class Vocabulary:
    """A DBoW2 vocabulary tree. Node 0 is the root; arrays are indexed by node id.

    Attributes:
        k: branching factor.
        levels: depth L.
        parents: (n,) int64, parent id of each node (-1 for the root).
        is_leaf: (n,) bool, whether the node is a word.
        descriptors: (n, 32) uint8 node centres (zeros for the root).
        weights: (n,) float64, idf weight of words (0 for inner nodes and never-seen words).
        scoring: DBoW2's ScoringType (0 = L1 norm).
        weighting: DBoW2's WeightingType (0 = tf-idf).
    """

    k: int
    levels: int
    parents: np.ndarray
    is_leaf: np.ndarray
    descriptors: np.ndarray
    weights: np.ndarray
    scoring: int = SCORING_L1_NORM
    weighting: int = WEIGHTING_TF_IDF

    @property
    def n_nodes(self) -> int:
        """Nodes without the root (the number of node lines in the text file)."""
        return len(self.parents) - 1

    @property
    def n_words(self) -> int:
        """Leaves of the tree."""
        return int(self.is_leaf[1:].sum())

    def children(self) -> np.ndarray:
        """(n, k) int64: the children of each node in id order, -1 padded."""
        out = np.full((len(self.parents), self.k), -1, np.int64)
        fill = np.zeros(len(self.parents), np.int64)
        for node in range(1, len(self.parents)):
            parent = self.parents[node]
            out[parent, fill[parent]] = node
            fill[parent] += 1
        return out

    def words_of(self, descriptors: np.ndarray) -> np.ndarray:
        """Node id of the word each descriptor falls into (descending to the nearest child, as DBoW2 does).

        Args:
            descriptors: (N, 32) uint8.

        Returns:
            (N,) int64 node ids of leaves.
        """
        descriptors = _check_descriptors(descriptors, "descriptors")
        return _descend(descriptors, self.children(), self.descriptors)

    def save_text(self, path: str | os.PathLike) -> None:
        """Write the vocabulary in DBoW2's text format (``ORBvoc.txt``'s), atomically."""
        lines = [f"{self.k} {self.levels} {self.scoring} {self.weighting}"]
        for node in range(1, len(self.parents)):
            desc = " ".join(str(int(b)) for b in self.descriptors[node])
            lines.append(f"{int(self.parents[node])} {int(self.is_leaf[node])} {desc} {float(self.weights[node]):.9g}")
        with atomic_output(path) as tmp:
            tmp.write_text("\n".join(lines))  # no trailing newline: see the module docstring

    @classmethod
    def load_text(cls, path: str | os.PathLike) -> Vocabulary:
        """Read a vocabulary in DBoW2's text format (ours or the upstream ``ORBvoc.txt``), checking it as
        DBoW2's loader would need it to be.

        Raises:
            InputError: naming the file and line when it does not follow the format.
        """
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as exc:
            raise InputError(f"{path}: cannot read the vocabulary ({exc.strerror})") from None
        except UnicodeDecodeError:
            raise InputError(f"{path}: not a DBoW2 text vocabulary (binary content)") from None
        lines = text.split("\n")
        if lines and lines[-1] == "":
            lines.pop()  # the upstream file ends with a newline; DBoW2 reads one spurious node from it
        head = lines[0].split() if lines else []
        if len(head) != 4 or not all(t.lstrip("-").isdigit() for t in head):
            raise InputError(f"{path}:1: header must be 'k L scoring weighting', got {lines[:1]!r}")
        k, levels, scoring, weighting = (int(t) for t in head)
        if not (0 <= k <= 20 and 1 <= levels <= 10 and 0 <= scoring <= 5 and 0 <= weighting <= 3):
            raise InputError(
                f"{path}:1: k = {k}, L = {levels}, scoring = {scoring}, weighting = {weighting}: DBoW2 needs "
                "0 <= k <= 20, 1 <= L <= 10, scoring in 0-5, weighting in 0-3"
            )
        n = len(lines)  # root + one node per line after the header
        parents = np.full(n, -1, np.int64)
        is_leaf = np.zeros(n, bool)
        descriptors = np.zeros((n, DESCRIPTOR_BYTES), np.uint8)
        weights = np.zeros(n, np.float64)
        for node in range(1, n):
            tokens = lines[node].split()
            if len(tokens) != 3 + DESCRIPTOR_BYTES:
                raise InputError(
                    f"{path}:{node + 1}: a node line has {3 + DESCRIPTOR_BYTES} fields "
                    f"(parent is_leaf d0..d31 weight), got {len(tokens)}"
                )
            try:
                parent, leaf = int(tokens[0]), int(tokens[1])
                desc = [int(t) for t in tokens[2:-1]]
                weight = float(tokens[-1])
            except ValueError:
                raise InputError(f"{path}:{node + 1}: non-numeric field in {lines[node][:80]!r}") from None
            if not 0 <= parent < node:
                raise InputError(f"{path}:{node + 1}: parent {parent} must be an earlier node (0 = root)")
            if leaf not in (0, 1) or not all(0 <= b <= 255 for b in desc):
                raise InputError(f"{path}:{node + 1}: is_leaf must be 0/1 and descriptor bytes 0-255")
            parents[node], is_leaf[node], descriptors[node], weights[node] = parent, bool(leaf), desc, weight
        has_children = np.zeros(n, bool)
        has_children[parents[1:]] = True
        if np.any(has_children & is_leaf):
            bad = int(np.flatnonzero(has_children & is_leaf)[0])
            raise InputError(f"{path}:{bad + 1}: node {bad} is marked a leaf but has children")
        return cls(k, levels, parents, is_leaf, descriptors, weights, scoring, weighting)


def full_tree_nodes(k: int, levels: int) -> int:
    """Nodes (without the root) of a complete tree: k + k**2 + ... + k**L."""
    return sum(k**level for level in range(1, levels + 1))


def _check_descriptors(descriptors: np.ndarray, what: str) -> np.ndarray:
    d = np.asarray(descriptors)
    if d.dtype != np.uint8 or d.ndim != 2 or d.shape[1] != DESCRIPTOR_BYTES:
        raise InputError(f"{what}: expected (N, {DESCRIPTOR_BYTES}) uint8 ORB descriptors, got {d.shape} {d.dtype}")
    return np.ascontiguousarray(d)


def hamming(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamming distances between every row of ``a`` (N, 32) and of ``b`` (M, 32), uint8 -> (N, M) int32."""
    x = a.view(np.uint64)[:, None, :] ^ b.view(np.uint64)[None, :, :]
    return np.bitwise_count(x).sum(axis=-1, dtype=np.int32)


def _majority(bits: np.ndarray, labels: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """k-majority centres: bit set where at least ceil(n/2) members have it (FORB::meanValue).

    Args:
        bits: (N, 256) uint8 unpacked descriptors (most significant bit first, as DBoW2 counts them).
        labels: (N,) cluster of each descriptor, in [0, k).

    Returns:
        ((k, 32) uint8 centres, (k,) member counts); centres of empty clusters are zeros.
    """
    counts = np.bincount(labels, minlength=k)
    sums = np.stack([bits[labels == c].sum(axis=0, dtype=np.int64) for c in range(k)])  # (k, 256)
    half = counts // 2 + counts % 2
    centres = np.packbits((sums >= half[:, None]) & (counts[:, None] > 0), axis=1)
    return centres, counts


def _kmeanspp(descriptors: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of k initial centres, chosen as DBoW2's initiateClustersKMpp does (probability ~ distance)."""
    first = int(rng.integers(len(descriptors)))
    chosen = [first]
    nearest = hamming(descriptors, descriptors[first : first + 1])[:, 0].astype(np.float64)
    while len(chosen) < k:
        total = nearest.sum()
        if total <= 0:
            break  # fewer distinct descriptors than k
        pick = int(np.searchsorted(np.cumsum(nearest), rng.uniform(0.0, total), side="left"))
        pick = min(pick, len(descriptors) - 1)
        chosen.append(pick)
        nearest = np.minimum(nearest, hamming(descriptors, descriptors[pick : pick + 1])[:, 0])
    return np.asarray(chosen)


def _kmajority(
    descriptors: np.ndarray, k: int, rng: np.random.Generator, max_iterations: int
) -> tuple[np.ndarray, np.ndarray]:
    """Cluster (N, 32) descriptors into at most k groups; returns ((c, 32) centres, (N,) labels in [0, c))."""
    if len(descriptors) <= k:
        return descriptors.copy(), np.arange(len(descriptors))
    centres = descriptors[_kmeanspp(descriptors, k, rng)]
    labels = np.argmin(hamming(descriptors, centres), axis=1)
    bits = np.unpackbits(descriptors, axis=1)
    for _ in range(max_iterations):
        means, counts = _majority(bits, labels, len(centres))
        centres = np.where((counts > 0)[:, None], means, centres)  # an emptied cluster keeps its old centre
        new = np.argmin(hamming(descriptors, centres), axis=1)
        if np.array_equal(new, labels):
            break
        labels = new
    used = np.flatnonzero(np.bincount(labels, minlength=len(centres)) > 0)
    remap = np.full(len(centres), -1, np.int64)
    remap[used] = np.arange(len(used))
    return centres[used], remap[labels]


def _descend(descriptors: np.ndarray, children: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Leaf node id of each descriptor: from the root, repeatedly the nearest child (first on ties)."""
    node = np.zeros(len(descriptors), np.int64)
    active = children[node, 0] >= 0
    while active.any():
        idx = np.flatnonzero(active)
        kids = children[node[idx]]  # (n, k)
        x = descriptors[idx].view(np.uint64)[:, None, :] ^ centres[np.maximum(kids, 0)].view(np.uint64)
        dist = np.bitwise_count(x).sum(axis=-1, dtype=np.int32)
        dist[kids < 0] = np.iinfo(np.int32).max
        node[idx] = kids[np.arange(len(idx)), np.argmin(dist, axis=1)]
        active[idx] = children[node[idx], 0] >= 0
    return node


def build_vocabulary(
    descriptors_per_image: list[np.ndarray], k: int = 10, levels: int = 4, *, seed: int = 0, max_iterations: int = 30
) -> Vocabulary:
    """Hierarchical k-majority tree over ORB descriptors, with idf word weights (DBoW2's ``create``).

    Args:
        descriptors_per_image: one (N_i, 32) uint8 array per training image (images are the documents of the
            idf weights).
        k: branching factor, 2-20.
        levels: depth L, 1-10.
        seed: seed of the kmeans++ draws.
        max_iterations: cap on the k-means iterations per node.

    Raises:
        ConfigError: for k or L outside DBoW2's range.
        InputError: for descriptors that are not (N, 32) uint8, or none at all.
    """
    if not 2 <= k <= 20 or not 1 <= levels <= 10:
        raise ConfigError(f"k = {k}, levels = {levels}: DBoW2's loader needs 2 <= k <= 20 and 1 <= L <= 10")
    per_image = [_check_descriptors(d, f"descriptors_per_image[{i}]") for i, d in enumerate(descriptors_per_image)]
    features = np.concatenate(per_image) if per_image else np.zeros((0, DESCRIPTOR_BYTES), np.uint8)
    if len(features) == 0:
        raise InputError("descriptors_per_image: no descriptors to build a vocabulary from")
    rng = np.random.default_rng(seed)
    parents, centres = [-1], [np.zeros(DESCRIPTOR_BYTES, np.uint8)]
    children: list[list[int]] = [[]]

    def step(parent: int, members: np.ndarray, level: int) -> None:  # DBoW2's HKmeansStep, depth first
        node_centres, labels = _kmajority(features[members], k, rng, max_iterations)
        first = len(parents)
        for c in range(len(node_centres)):
            parents.append(parent)
            centres.append(node_centres[c])
            children.append([])
            children[parent].append(first + c)
        if level < levels:
            for c in range(len(node_centres)):
                group = members[labels == c]
                if len(group) > 1:
                    step(first + c, group, level + 1)

    step(0, np.arange(len(features)), 1)
    n = len(parents)
    child_table = np.full((n, k), -1, np.int64)
    for node, kids in enumerate(children):
        child_table[node, : len(kids)] = kids
    centre_array = np.asarray(centres, np.uint8)
    is_leaf = child_table[:, 0] < 0
    is_leaf[0] = False
    # idf: ln(N_images / N_images in which the word occurs), DBoW2's setNodeWeights for TF_IDF.
    seen = np.zeros(n, np.int64)
    for d in per_image:
        if len(d):
            seen[np.unique(_descend(d, child_table, centre_array))] += 1
    weights = np.where(is_leaf & (seen > 0), np.log(len(per_image) / np.maximum(seen, 1)), 0.0)
    return Vocabulary(k, levels, np.asarray(parents, np.int64), is_leaf, centre_array, weights)


def orb_descriptors(
    images: list[np.ndarray],
    n_features: int = 1000,
    scale_factor: float = 1.2,
    n_levels: int = 8,
    fast_threshold: int = 7,
) -> list[np.ndarray]:
    """ORB descriptors of each image with OpenCV and ORB-SLAM3's extractor settings (see
    :attr:`VocabularyConfig.fast_threshold`).

    Args:
        images: (H, W) uint8 grey or (H, W, 3) uint8 RGB images.

    Returns:
        One (N_i, 32) uint8 array per image (N_i may be 0 for a blank image).
    """
    orb = cv2.ORB_create(nfeatures=n_features, scaleFactor=scale_factor, nlevels=n_levels, fastThreshold=fast_threshold)
    out = []
    for i, image in enumerate(images):
        img = np.asarray(image)
        if img.dtype != np.uint8 or img.ndim not in (2, 3):
            raise InputError(f"images[{i}]: expected (H, W) or (H, W, 3) uint8, got {img.shape} {img.dtype}")
        grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
        _, desc = orb.detectAndCompute(grey, None)
        out.append(desc if desc is not None else np.zeros((0, DESCRIPTOR_BYTES), np.uint8))
    return out


def render_training_views(config: VocabularyConfig) -> list[np.ndarray]:
    """Grey renders of random views in training scenes (seeds below 2**31), for the vocabulary.

    Needs the simulation extra (MuJoCo). Layouts cycle through :data:`agninav.sim.generate.LAYOUTS`.
    """
    from agninav.config import CalibratedCamera, CameraMount, PinholeCamera
    from agninav.sim.collision import CollisionWorld
    from agninav.sim.generate import LAYOUTS, generate_scene
    from agninav.sim.render import SceneRenderer
    from agninav.sim.synth import sample_pose

    camera = CalibratedCamera(
        PinholeCamera.from_hfov(config.width, config.height, math.radians(config.hfov_deg)),
        CameraMount(z_cam=config.camera_height_m),
    )
    layouts = sorted(LAYOUTS)
    rng = np.random.default_rng([config.seed, 0x0B])
    views = []
    with SceneRenderer(config.width, config.height) as renderer:
        for i in range(config.scenes):
            scene = generate_scene(int(rng.integers(MAX_TRAINING_SEED)), layouts[i % len(layouts)])
            renderer.set_scene(scene)
            world = CollisionWorld(scene)
            for _ in range(config.views_per_scene):
                pose = sample_pose(scene, world, config.camera_height_m, rng)
                views.append(cv2.cvtColor(renderer.render(camera, pose, rng).rgb, cv2.COLOR_RGB2GRAY))
    return views


def build_from_renders(config: VocabularyConfig) -> Vocabulary:
    """Render training views, extract ORB descriptors and build the vocabulary (logs the time of each)."""
    t0 = time.perf_counter()
    views = render_training_views(config)
    t1 = time.perf_counter()
    descriptors = orb_descriptors(views, config.n_features, config.scale_factor, config.n_levels, config.fast_threshold)
    t2 = time.perf_counter()
    vocabulary = build_vocabulary(
        descriptors, config.k, config.levels, seed=config.seed, max_iterations=config.max_iterations
    )
    t3 = time.perf_counter()
    log.info(
        "ORB vocabulary k=%d L=%d: %d views rendered in %.1f s, %d descriptors in %.1f s, %d nodes / %d words "
        "clustered in %.1f s",
        config.k,
        config.levels,
        len(views),
        t1 - t0,
        sum(len(d) for d in descriptors),
        t2 - t1,
        vocabulary.n_nodes,
        vocabulary.n_words,
        t3 - t2,
    )
    return vocabulary


def vocabulary_path(cache_dir: str | os.PathLike | None = None, config: VocabularyConfig | None = None) -> Path:
    """The vocabulary file ORB-SLAM3 should load.

    ``$PYORBSLAM3_VOCAB`` when set (e.g. the upstream ``ORBvoc.txt``, the better choice); otherwise the
    project's own vocabulary for ``config``, built once into ``cache_dir`` (default
    ``$XDG_CACHE_HOME/agninav`` or ``~/.cache/agninav``) under a name that encodes the config.

    Raises:
        ConfigError: when ``$PYORBSLAM3_VOCAB`` is set but names no file.
    """
    env = os.environ.get(VOCAB_ENV)
    if env:
        if not os.path.isfile(env):
            raise ConfigError(f"{VOCAB_ENV} = {env!r}: no such file (unset it to build the project's vocabulary)")
        return Path(env)
    config = config or VocabularyConfig()
    if cache_dir is None:
        cache_dir = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "agninav"
    c = config
    name = (
        f"orbvoc-k{c.k}-L{c.levels}-s{c.scenes}x{c.views_per_scene}-{c.width}x{c.height}-f{c.hfov_deg:g}"
        f"-z{c.camera_height_m:g}-n{c.n_features}-{c.scale_factor:g}x{c.n_levels}-t{c.fast_threshold}-i{c.max_iterations}"
        f"-seed{c.seed}.txt"
    )
    path = Path(cache_dir) / name
    if not path.is_file():
        build_from_renders(config).save_text(path)
    return path

"""Benchmark: the 3D network's training and inference speed, and what it learns from transferred labels.

    python benchmarks/learn3d.py [--points 1000000] [--train-steps 3] [--predict-points N] [--width 1.0]
                                 [--device cpu] [--threads 2] [--loop bridge,corridor] [--loop-steps 200]
                                 [--loop-width 0.25] [--loop-points 1024] [--loop-labels refined|projected]
                                 [--loop-block M] [--skip-speed]

1. Speed, on a synthetic survey of ``--points`` points (ground, walls, columns, vegetation at UTM
   coordinates), the paper's network (``--width 1``: NetConfig defaults, 4,096 points per
   10 x 10 m block, k = 20, batch 8):
   - training: points per second through forward + backward + Adam step of sampled blocks,
     ours against the reference formulation (:mod:`crossdomain.testing.learn3d`: EdgeConv on
     concatenated [x_j - x_i, x_i] edge features, kNN with autograd, the head on the repeated
     global feature, as the PointNet / DGCNN reference code does it) on the same batches;
   - inference: the forward batch, ours against the reference; the forward passes alone over
     the whole cloud's block subsets (counted: every point lies in four blocks), the floor of
     whole-cloud inference; and :func:`~crossdomain.learn3d.predict.predict_labels` over the
     whole cloud (or over a survey of ``--predict-points``), timed against its own floor.
   Wall and CPU seconds (both threads) and the peak RSS are printed; ``--threads`` torch threads.
2. The loop, on the demo's bridge and on the lidar corridor (``--loop``): a pixel classifier
   trained on two photos segments every photo of the scene, labels are transferred to the cloud
   and refined (region growing, and on the bridge the paper's filter rules), and a network is
   trained on those labels only (``confidence`` weighting the loss, unlabelled points ignored;
   ``--loop-steps`` steps at ``--loop-width``, ``--loop-points`` points per block; which
   transfer output it learns from and the block side: :data:`LOOP_DEFAULTS`, per scene). It then
   labels every point of that scene and of a held-out scene (the bridge: another seed, a 28 m
   span, a 5 m clearance; the corridor: another 24 m stretch with other debris), and
   transfer labels the held-out scene from its own photos with the same pixel classifier. mIoU
   against the ground truth, which no step saw.

Prints the figures and the ratios (> 1: ours faster); the checks it prints must hold.
"""

from __future__ import annotations

import argparse
import os
import resource
import time
from dataclasses import dataclass

import crossdomain  # noqa: F401  first, before torch loads: OpenMP threads wait passively (crossdomain/__init__.py)
import numpy as np
from _machine import load  # benchmarks/_machine.py (this folder is on sys.path when run as a script)


def survey(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """n points: half ground, a quarter wall, columns and vegetation; labels 0..3; UTM-sized."""
    rng = np.random.default_rng(seed)
    s = np.sqrt(n / 1e6)
    n_ground, n_wall, n_col = n // 2, n // 4, n // 8
    n_veg = n - n_ground - n_wall - n_col
    ground = np.c_[rng.uniform(0, 100 * s, n_ground), rng.uniform(0, 50 * s, n_ground), rng.normal(0, 0.02, n_ground)]
    wall = np.c_[rng.uniform(0, 100 * s, n_wall), rng.normal(20 * s, 0.01, n_wall), rng.uniform(0, 8, n_wall)]
    theta = rng.uniform(0, 2 * np.pi, n_col)
    cx = 20 * s + 20 * s * rng.integers(0, 4, n_col)
    col = np.c_[cx + 0.5 * np.cos(theta), 35 * s + 0.5 * np.sin(theta), rng.uniform(0, 6, n_col)]
    centres = rng.uniform([0, 0, 1], [100 * s, 50 * s, 3], size=(max(1, n_veg // 5_000), 3))
    veg = centres[rng.integers(0, len(centres), n_veg)] + rng.normal(0, [1.0, 1.0, 0.6], (n_veg, 3))
    xyz = np.concatenate([ground, wall, col, veg]) + np.array([455_000.0, 5_400_000.0, 500.0])
    labels = np.repeat(np.arange(4, dtype=np.int32), [n_ground, n_wall, n_col, n_veg])
    order = rng.permutation(n)
    return xyz[order], labels[order]


class Clock:
    """Wall and process CPU seconds of a span (CPU time: both threads, so up to 2 x wall on 2 cores)."""

    def __enter__(self):
        self.wall0, self.cpu0 = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall, self.cpu = time.perf_counter() - self.wall0, time.process_time() - self.cpu0

    def __str__(self) -> str:
        return f"{self.wall:.1f} s wall ({self.cpu:.1f} s CPU)"


def peak_rss_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def speed(args) -> None:
    import torch

    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.learn3d.blocks import CellIndex, LabelledCloud, TrainingBlocks, inference_rows, scene_z_range
    from crossdomain.learn3d.config import NetConfig, TrainConfig
    from crossdomain.learn3d.net import DGPointNet, parameter_count
    from crossdomain.learn3d.predict import predict_labels
    from crossdomain.learn3d.train import point_loss
    from crossdomain.testing.learn3d import forward_reference

    device = torch.device(args.device)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    xyz, labels = survey(args.points)
    config = TrainConfig(net=NetConfig(num_classes=4).scaled(args.width), device=args.device)
    torch.manual_seed(0)
    net = DGPointNet(config.net).to(device)
    print(f"survey: {len(xyz):,} points; network width {args.width:g}: {parameter_count(net):,} parameters, "
          f"{config.blocks.num_points} points per {config.blocks.block_size_m:g} m block, k = {config.net.k}, "
          f"batch {config.batch_size}, device {args.device}, torch threads {torch.get_num_threads()}")
    print(f"before: {load()}")
    sampler = TrainingBlocks([LabelledCloud.from_cloud(PointCloud(xyz, {"labels": labels}), name="survey")], config.blocks)
    batches = [sampler.sample(config.batch_size, np.random.default_rng([0, i]), config) for i in range(args.train_steps + 1)]
    w_class = torch.ones(4, device=device)

    def train_steps(forward) -> Clock:
        opt = torch.optim.Adam(net.parameters(), lr=1e-4)
        net.train()
        clock = Clock()
        for i, (f, lab, conf) in enumerate(batches):
            if i == 1:  # the first step warms up
                sync()
                clock.__enter__()
            x = torch.from_numpy(f).to(device)
            loss = point_loss(forward(x), torch.from_numpy(lab).to(device), torch.from_numpy(conf).to(device), w_class)
            opt.zero_grad()
            loss.backward()
            opt.step()
        sync()
        clock.__exit__()
        return clock

    state = {k: v.clone() for k, v in net.state_dict().items()}
    ours = train_steps(net)
    net.load_state_dict(state)
    ref = train_steps(lambda x: forward_reference(net, x))
    net.load_state_dict(state)
    pts = config.batch_size * config.blocks.num_points * args.train_steps
    print(f"training, {args.train_steps} steps of {config.batch_size} blocks ({pts:,} points): ours {ours} = "
          f"{pts / ours.wall:,.0f} points/s wall, {pts / ours.cpu:,.0f} per CPU-s; reference formulation {ref} = "
          f"{pts / ref.wall:,.0f} points/s wall; ratio (wall) {ref.wall / ours.wall:.2f}, (CPU) {ref.cpu / ours.cpu:.2f}; "
          f"peak RSS so far {peak_rss_gib():.2f} GiB")

    net.eval()
    x = torch.from_numpy(batches[0][0]).to(device)
    with torch.inference_mode():
        runs = {}
        for name, fn in (("ours", net), ("reference", lambda v: forward_reference(net, v))):
            fn(x)
            sync()
            with Clock() as c:
                out = fn(x)
                sync()
            runs[name] = (c, out)
        same = torch.allclose(runs["ours"][1], runs["reference"][1], atol=1e-3)
    batch_pts = config.batch_size * config.blocks.num_points
    fwd = runs["ours"][0]
    print(f"inference batch ({batch_pts:,} points): ours {fwd}, reference {runs['reference'][0]}, ratio (wall) "
          f"{runs['reference'][0].wall / fwd.wall:.2f}, (CPU) {runs['reference'][0].cpu / fwd.cpu:.2f}")
    # the floor: the network's forward passes alone over as many batches as the whole-cloud run makes

    def batches_of(points: np.ndarray) -> tuple[int, int]:
        index = CellIndex.build(points, config.blocks.block_size_m / 2)
        n = sum(len(subsets) for _, subsets in inference_rows(points, index, config.blocks, scene_z_range(points), 0))
        return n, -(-n // config.batch_size)  # an upper bound: a row's last batch may be short

    n_sub, n_batches = batches_of(xyz)
    print(f"the survey's {len(xyz):,} points make {n_sub:,} block subsets of <= {config.blocks.num_points} points "
          f"({n_sub * config.blocks.num_points / len(xyz):.2f} network points per cloud point), {n_batches} batches: "
          f"the forward passes alone {n_batches * fwd.wall:.0f} s wall ({n_batches * fwd.cpu:.0f} s CPU) = "
          f"{len(xyz) / (n_batches * fwd.wall):,.0f} points/s wall, {len(xyz) / (n_batches * fwd.cpu):,.0f} per CPU-s")
    if args.predict_points and args.predict_points < len(xyz):
        xyz = survey(args.predict_points, seed=1)[0]
        n_sub, n_batches = batches_of(xyz)
    rss0 = peak_rss_gib()
    with Clock() as whole:
        pred = predict_labels(xyz, net, blocks=config.blocks, batch_size=config.batch_size, progress=args.progress)
        sync()
    floor_wall, floor_cpu = n_batches * fwd.wall, n_batches * fwd.cpu
    labelled = bool((pred.labels >= 0).all() and ((pred.score > 0) & (pred.score <= 1)).all())
    print(f"predict_labels over a whole survey of {len(xyz):,} points ({n_sub:,} block subsets): {whole} = "
          f"{len(xyz) / whole.wall:,.0f} points/s wall, {len(xyz) / whole.cpu:,.0f} per CPU-s; peak RSS {peak_rss_gib():.2f} GiB "
          f"(before {rss0:.2f})")
    print(f"  its floor, {n_batches} forward batches alone at the timed batch: {floor_wall:.1f} s wall ({floor_cpu:.1f} s CPU); "
          f"whole-cloud / floor (CPU) {whole.cpu / floor_cpu:.2f}")
    print(f"after: {load()}")
    checks = {"the rearranged network equals the reference formulation": bool(same),
              "every point labelled with a score in (0, 1]": labelled,
              "whole-cloud inference within 1.5 x its forward passes (CPU time)": whole.cpu <= 1.5 * floor_cpu}
    for k, v in checks.items():
        print(f"check: {k}: {v}")
    assert all(checks.values())


def scan_speed(args) -> None:
    """Seconds to label one scan of ``--scan-points`` at ``--width`` (median of 3), ours against
    the previous implementation (every block padded to 4,096 points and run whole)."""
    import torch

    from crossdomain.learn3d.config import BlockConfig, NetConfig
    from crossdomain.learn3d.net import DGPointNet
    from crossdomain.learn3d.predict import predict_labels, prepare_scan
    from crossdomain.testing.learn3d import lidar_scan, predict_padded_reference

    xyz = lidar_scan(args.scan_points)
    kept, _ = prepare_scan(xyz)
    torch.manual_seed(0)
    net = DGPointNet(NetConfig(num_classes=8).scaled(args.width)).eval()
    blocks = BlockConfig()
    print(f"\n== per-scan: {len(xyz):,} points ({len(kept):,} after the 0.1 m cubes), width {args.width:g}, "
          f"threads {torch.get_num_threads()}; before: {load()}")
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    for dev in devices:
        net = net.to(dev)
        sync = torch.cuda.synchronize if dev == "cuda" else (lambda: None)
        ours, ref = [], []
        for _ in range(3):
            with Clock() as c:
                p = predict_labels(kept, net, blocks=blocks, device=dev)
                sync()
            ours.append(c)
        line = f"{dev}: ours median {sorted(ours, key=lambda c: c.wall)[1]}"
        if dev == "cpu":
            with Clock() as c:
                labels, score = predict_padded_reference(kept, net.cpu(), blocks=blocks)
            ref.append(c)
            same = bool(np.array_equal(labels, p.labels) and np.abs(score - p.score).max() <= 1e-5)
            med = sorted(ours, key=lambda c: c.wall)[1]
            line += (f"; previous implementation (padded blocks) {c}; ratio (wall) {c.wall / med.wall:.1f}, "
                     f"(CPU) {c.cpu / med.cpu:.1f}; same labels, scores within 1e-5: {same}")
        print(line)
    print(f"after: {load()}")


KITTI = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "data", "real",
                     "semantickitti_open3dml_samples")
#: Half the horizontal field of view of KITTI's colour camera (about 81 degrees in all). The
#: seq01 calibration holds only ``Tr`` (velodyne -> camera 0), whose optical axis is the
#: velodyne's +x (its third row is about (1, 0, 0)), so the wedge is |atan2(y, x)| <= 40.5 degrees.
KITTI_HALF_FOV_DEG = 40.5


def kitti(args) -> None:
    """SemanticKITTI worked example: labels kept only inside the forward camera wedge (what a
    transfer from that camera can label at best), a network trained on three frames' wedge
    labels and scored on a frame it never saw, per class, against that frame's wedge labels."""
    import tempfile
    from pathlib import Path

    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.learn3d.config import BlockConfig, NetConfig, TrainConfig
    from crossdomain.learn3d.predict import PointLabeller, prepare_scan
    from crossdomain.learn3d.train import train_network
    from crossdomain.metrics import segmentation_scores

    if not os.path.isdir(KITTI):
        print(f"\n== SemanticKITTI: {KITTI} not present, skipped")
        return

    def frame(part: str, points: str, labels: str):
        xyz = np.load(os.path.join(KITTI, part, points)).astype(np.float64)
        lab = np.load(os.path.join(KITTI, part, labels)).reshape(-1).astype(np.int64) - 1  # 0 unlabelled -> -1
        wedge = (xyz[:, 0] > 0) & (np.abs(np.degrees(np.arctan2(xyz[:, 1], xyz[:, 0]))) <= KITTI_HALF_FOV_DEG)
        return xyz, lab, np.where(wedge, lab, -1)

    seq = "seq01_frames_000000-000002"
    train = [frame(seq, f"kitti_01_points_{i:06d}.npy", f"kitti_01_labels_{i:06d}.npy") for i in range(3)]
    # urban 000700 is left out: its points lie about 100 m off the origin (y -157..-25 m), not in
    # its sensor's frame, and no pose comes with it, so no camera wedge can be placed
    test_xyz, test_truth, test_wedge = frame("demo_000700_000750", "points/000750.npy", "labels/000750.npy")
    print(f"\n== SemanticKITTI (x, y, z only): training frames seq01 0-2 (a highway), held out urban 000750; "
          f"wedge +-{KITTI_HALF_FOV_DEG} deg about +x; before: {load()}")
    for i, (xyz, lab, wedge) in enumerate(train + [(test_xyz, test_truth, test_wedge)]):
        print(f"frame {i}: {len(xyz):,} points, {np.mean(lab >= 0):.1%} labelled, {np.mean(wedge >= 0):.1%} inside the wedge")
    clouds = []
    for xyz, _, wedge in train:   # the labeller's preparation: +-15 m crop, 0.1 m cubes (a cube: its first point's label)
        kept, of_point = prepare_scan(xyz)
        first = np.full(len(kept), -1, np.int64)
        rows = np.flatnonzero(of_point >= 0)
        first[of_point[rows[::-1]]] = rows[::-1]
        clouds.append(PointCloud(kept, {"labels": wedge[first].astype(np.int32)}))
    C = 19
    cfg = TrainConfig(net=NetConfig().scaled(args.loop_width), blocks=BlockConfig(10.0, args.loop_points), epochs=1,
                      steps_per_epoch=args.kitti_steps, batch_size=8, device=args.device)
    out = Path(tempfile.mkdtemp()) / "kitti.pt"
    with Clock() as c:
        train_network(clouds, out, config=cfg, progress=args.progress)
    print(f"network (width {args.loop_width:g}, {args.loop_points} points per 10 m block) trained for {args.kitti_steps} "
          f"steps on the wedge labels of 3 frames (cropped, 0.1 m): {c}")
    labeller = PointLabeller(out, device=args.device)
    with Clock() as c:
        pred = labeller.predict(test_xyz)
    near = (np.abs(test_xyz[:, :2]) <= 15.0).all(axis=1)
    print(f"held-out frame labelled: {c}")
    for what, truth in (("its wedge labels", test_wedge), ("all its labels within the 15 m crop", np.where(near, test_truth, -1))):
        s = segmentation_scores(pred.labels, truth, num_classes=C)
        present = [k for k in range(C) if (truth == k).sum() >= 50]
        per = ", ".join(f"{k}: {s['per_class'][str(k)]['iou']:.3f}" for k in present)
        m = np.mean([s["per_class"][str(k)]["iou"] for k in present])
        print(f"against {what}: per-class IoU (classes of >= 50 points; learning ids 0-18) {per}; mean {m:.3f}")
    print(f"after: {load()}")


@dataclass(eq=False)
class Scene:
    """A labelled cloud and its photos; ``truth`` is for scoring only."""

    cloud: object
    views: list
    truth: np.ndarray


def bridge_scenes():
    """The demo's bridge (training) and a bridge no step saw (another seed, a longer span and a
    higher deck), each with its photos; the demo's training photos and refinement."""
    from dataclasses import replace

    from crossdomain.pipelines.bridge.demo import DemoConfig
    from crossdomain.synthetic.bridge import make_bridge_scene

    demo = DemoConfig()
    scenes = []
    for cfg in (demo.scene, replace(demo.scene, seed=1, span_m=28.0, clearance_m=5.0)):
        b = make_bridge_scene(cfg)
        scenes.append(Scene(b.cloud, b.views, b.cloud.fields["labels"].astype(np.int64)))
    return b.class_map, scenes[0], scenes[1], demo.train_views, demo.bridge, demo.rf_estimators


def corridor_scenes():
    """The lidar corridor: scans 0-11 (x 0-24 m) to train, scans 18-29 (x 36-60 m: other debris,
    another stretch of the path) held out, each merged in the world frame and cropped to its
    stretch, with photos from every other scan pose (four headings). Refinement is the bridge's
    region growing without its bridge-specific filter rules."""
    from dataclasses import replace

    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.pipelines.bridge.workflow import BridgeConfig
    from crossdomain.synthetic.corridor import corridor_sequence
    from crossdomain.synthetic.corridor_photos import corridor_photos

    seq = corridor_sequence(n_scans=30, step_m=2.0, azimuth_step_deg=0.2, seed=0)
    scenes = []
    for scans, (x0, x1) in ((range(0, 12), (0.0, 24.0)), (range(18, 30), (36.0, 60.0))):
        xyz = np.concatenate([seq.world_from_scan[i].apply(seq.points_in_scan[i]) for i in scans])
        lab = np.concatenate([seq.labels[i] for i in scans])
        keep = (xyz[:, 0] >= x0) & (xyz[:, 0] < x1)
        views = corridor_photos(seq, scan_indices=list(scans)[::2], seed=scans[0])
        scenes.append(Scene(PointCloud(xyz[keep]), views, lab[keep].astype(np.int64)))
    return seq.class_map, scenes[0], scenes[1], (0, 6), replace(BridgeConfig(), rules=()), 50


#: Per scene: the transfer output the network learns from and the block side (m). The bridge:
#: the refined labels (the paper's pipeline, whose filter rules are made for bridges) and the
#: paper's 10 m blocks. The corridor: the projected labels (region growing without the bridge's
#: rules joins columns and doors to the walls they touch: refined column IoU 0.19, door 0.09,
#: against 0.81 and 0.52 projected) and 4 m blocks (an 8 m wide, 3 m high corridor puts ~116,000
#: points in a 10 m block, of which 1,024 are sampled, under 1 %: too few on a column or a door;
#: a 4 m block holds ~22,500).
LOOP_DEFAULTS = {"bridge": ("refined", 10.0), "corridor": ("projected", 4.0)}


def transferred(scene: Scene, segment, cm, refine_config) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(projected labels, refined labels, transfer confidence) of a scene's cloud from its photos."""
    from crossdomain.pipelines.bridge.workflow import refine_labels
    from crossdomain.transfer.labels import PrecomputedSegmentations, transfer_labels

    masks = {v.name: segment(v.image) for v in scene.views}
    tr = transfer_labels(scene.cloud, scene.views, PrecomputedSegmentations(cm, masks), config=refine_config.transfer,
                         progress=False)
    projected = tr.cloud.fields["labels"]
    refined = refine_labels(tr.cloud, cm, config=refine_config, labels=projected).labels
    return projected, refined, np.clip(tr.cloud.fields["confidence"], 0, 1).astype(np.float32)


def loop(args, name: str) -> None:
    """Photos -> transferred labels -> a network trained on them only -> every point, scored."""
    import tempfile
    from pathlib import Path

    import torch

    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.learn3d.config import BlockConfig, NetConfig, TrainConfig
    from crossdomain.learn3d.predict import PointLabeller
    from crossdomain.learn3d.train import train_network
    from crossdomain.metrics import segmentation_scores
    from crossdomain.segmenters.pixel_rf import train_pixel_classifier

    print(f"\n== {name}: before: {load()}")
    with Clock() as c:
        cm, train, test, train_views, refine_config, rf_trees = (bridge_scenes if name == "bridge" else corridor_scenes)()
        seg = train_pixel_classifier([train.views[i].image for i in train_views], [train.views[i].mask for i in train_views],
                                     class_map=cm, n_estimators=rf_trees, seed=0)
        segment = lambda image: seg.segment(image).label_image()  # noqa: E731
        projected, refined, conf = transferred(train, segment, cm, refine_config)
        test_projected, test_refined, _ = transferred(test, segment, cm, refine_config)
    print(f"{name}: training scene {len(train.cloud):,} points, {len(train.views)} photos; held-out scene "
          f"{len(test.cloud):,} points, {len(test.views)} photos; pixel classifier on photos {list(train_views)}; "
          f"transfer + refinement of both: {c}; labelled by transfer: {np.mean(projected >= 0):.1%} projected, "
          f"{np.mean(refined >= 0):.1%} refined")
    present = [k for k in range(len(cm)) if (train.truth == k).any() and (name != "bridge" or k > 0)]
    source, block_m = LOOP_DEFAULTS[name]
    source = args.loop_labels or source
    block_m = args.loop_block or block_m
    learn = refined if source == "refined" else projected
    cfg = TrainConfig(net=NetConfig().scaled(args.loop_width), blocks=BlockConfig(block_m, args.loop_points),
                      epochs=args.loop_epochs, steps_per_epoch=args.loop_steps // args.loop_epochs, batch_size=8,
                      device=args.device, precise_bn_batches=8)
    out = Path(tempfile.mkdtemp()) / f"{name}.pt"
    if source == "refined":   # the transfer's confidence where refinement kept its label, else 0.5
        conf = np.where(refined == projected, conf, 0.5).astype(np.float32)
    train_cloud = PointCloud(train.cloud.xyz, {"labels": learn, "confidence": conf})
    with Clock() as c:
        train_network([train_cloud], out, class_map=cm, config=cfg, progress=args.progress)
    steps = cfg.steps_per_epoch * cfg.epochs
    print(f"network (width {args.loop_width:g}: {sum(p.numel() for p in torch.load(out, weights_only=True)['state_dict'].values()):,} "
          f"numbers; {args.loop_points} points per {cfg.blocks.block_size_m:g} m block, k = {cfg.net.k}, batch 8) trained "
          f"on the {source} transferred labels only for {steps} steps: {c}, {c.wall / steps:.1f} s wall per step; "
          f"peak RSS {peak_rss_gib():.2f} GiB")
    labeller = PointLabeller(out, device=args.device, crop_m=None, voxel_m=None)  # whole scenes, not scans
    with Clock() as c:
        net_train, net_test = labeller(train.cloud.xyz), labeller(test.cloud.xyz)
    print(f"network labels of both scenes: {c}")

    def row(what: str, labels: np.ndarray, truth: np.ndarray) -> tuple[str, float]:
        s = segmentation_scores(labels, truth, num_classes=len(cm), class_names=cm.names, mean_over=present)
        per = " | ".join(f"{s['per_class'][cm.names[k]]['iou']:.3f}" for k in present)
        # coverage-matched: on the points the scene's refined transfer labelled only
        covered = (refined if truth is train.truth else test_refined) >= 0
        m = segmentation_scores(np.where(covered, labels, -1), np.where(covered, truth, -1), num_classes=len(cm),
                                mean_over=present)["miou"]
        return f"| {what} | {np.mean(labels >= 0):.0%} | {per} | {s['miou']:.3f} | {m:.3f} | {s['oa']:.3f} |", s["miou"]

    print(f"mIoU over {', '.join(cm.names[k] for k in present)} against the ground truth (no step saw it); "
          "OA counts unlabelled points as wrong")
    print(f"| labels | labelled | {' | '.join(cm.names[k] for k in present)} | mIoU | mIoU where refined transfer "
          "labelled | OA |")
    print("|---" * (len(present) + 5) + "|")
    results = {}
    for what, labels, truth in (("transfer, projected (training scene)", projected, train.truth),
                                ("transfer, refined (training scene)", refined, train.truth),
                                ("network, training scene", net_train, train.truth),
                                ("transfer, projected (held-out scene, its photos)", test_projected, test.truth),
                                ("transfer, refined (held-out scene, its photos)", test_refined, test.truth),
                                ("network, held-out scene (no photo used)", net_test, test.truth)):
        line, results[what] = row(what, labels, truth)
        print(line)
    print(f"after: {load()}")
    checks = {"the network labels every point of both scenes": bool((net_train >= 0).all() and (net_test >= 0).all())}
    for k, v in checks.items():
        print(f"check: {k}: {v}")
    assert all(checks.values())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--points", type=int, default=1_000_000)
    p.add_argument("--train-steps", type=int, default=3)
    p.add_argument("--predict-points", type=int, default=None,
                   help="run the whole-cloud inference on a survey of this many points instead (default: --points)")
    p.add_argument("--width", type=float, default=1.0)
    p.add_argument("--device", default="cpu")
    p.add_argument("--loop", default="bridge,corridor", help="scenes of the transferred-label loop ('' for none)")
    p.add_argument("--loop-steps", type=int, default=200)
    p.add_argument("--loop-epochs", type=int, default=2)
    p.add_argument("--loop-width", type=float, default=0.25)
    p.add_argument("--loop-points", type=int, default=1024)
    p.add_argument("--loop-labels", choices=("refined", "projected"), default=None,
                   help="transfer output the network learns from [default: per scene, LOOP_DEFAULTS]")
    p.add_argument("--loop-block", type=float, default=None, help="block side, m [default: per scene, LOOP_DEFAULTS]")
    p.add_argument("--scan-points", type=int, default=5742, help="per-scan timing: points of the scan (0: skip)")
    p.add_argument("--kitti-steps", type=int, default=0, help="SemanticKITTI example: training steps (0: skip)")
    p.add_argument("--skip-speed", action="store_true")
    p.add_argument("--progress", action="store_true")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads (the issue's figure: 2 cores)")
    args = p.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    print(f"cores: {os.cpu_count()}, torch threads: {torch.get_num_threads()}")
    if args.scan_points:
        scan_speed(args)
    if not args.skip_speed:
        speed(args)
    for name in filter(None, args.loop.split(",")):
        loop(args, name)
    if args.kitti_steps:
        kitti(args)


if __name__ == "__main__":
    main()

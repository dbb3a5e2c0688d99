"""Benchmark: the five ``--arch`` networks on the same synthetic roads, and bagging ensembles of
1..5 members (counterparts of the lane paper's Figs. 9-11).

    python benchmarks/learn3d_archs.py [--archs dgpointnet,pointnet,pointnet2,dgcnn,contextual]
        [--trained dgpointnet,contextual] [--width 0.125] [--points 256] [--block 4] [--steps 300]
        [--speed-steps 10] [--batch 4] [--lr 0.01] [--ensemble 5] [--ensemble-arch dgcnn]
        [--ensemble-steps 150] [--threads N] [--device cpu] [--png learn3d_archs.png]

Data: :func:`crossdomain.synthetic.road.make_road` roads (paint N(0.62, 0.13) on asphalt
N(0.22, 0.09), curbs, sidewalks, cars, poles, trees, stray returns, density falling with range),
class 1 on paint, 0 on everything else. Two training roads (seeds 0 and 1: straight, and a
curve with a dashed line) on the 0-1 intensity scale; two held-out roads of other seeds,
headings, curvature, lane counts and dashes on the lane paper's 0-100 scale (the features are
normalised per sensor scale, so a network trained on one scale reads the other). Every network
reads ``--features intensity`` and is trained with the same settings, seed and steps.

Per architecture of ``--archs``, at the same ``--width`` of its published sizes: parameters; FLOPs per point
(twice the multiply-adds of the matrix products of one forward pass of a ``--points`` block in
eval mode, as ``torch.utils.flop_counter`` counts them; kNN searches and sampling not counted);
training points per second (forward + backward + Adam step of sampled blocks); inference points
per second of :func:`~crossdomain.learn3d.predict.predict_labels` over the first held-out road
(every point is in four blocks). Those of ``--trained`` are trained ``--steps`` steps and scored
on both held-out roads (mIoU and marking IoU); the others ``--speed-steps`` steps, for the
timings only (the shared 2-core machine has not the CPU time to train all five).

Then ``--ensemble`` members of ``--ensemble-arch`` by bagging without replacement
(:mod:`crossdomain.learn3d.ensemble`): class accuracy (per class and mean) of the ensembles of
the first 1..N members on the held-out roads, and the ensemble of 3 against its best member.
Writes a PNG with three titled panels: complexity, inference time, accuracy against the number
of ensembled models.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from _machine import load  # benchmarks/_machine.py (this folder is on sys.path when run as a script)

ARCHS = ("dgpointnet", "pointnet", "pointnet2", "dgcnn", "contextual")


def roads():
    """(train clouds, test clouds) with labels 1 on paint; test intensity on 0-100."""
    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.synthetic.road import RoadConfig, make_road

    def cloud(cfg, scale):
        s = make_road(cfg)
        return PointCloud(s.cloud.xyz, {"intensity": s.cloud.fields["intensity"] * scale,
                                        "labels": (s.marking >= 0).astype(np.int32)})

    common = dict(length_m=40.0, density_per_m2=60.0)
    train = [cloud(RoadConfig(n_markings=4, heading_deg=10.0, seed=0, **common), 1.0),
             cloud(RoadConfig(n_markings=3, heading_deg=70.0, curvature_per_m=0.01, dashed=(1,), seed=1, **common), 1.0)]
    test = [cloud(RoadConfig(n_markings=5, heading_deg=-35.0, curvature_per_m=-0.006, dashed=(2,), seed=7, **common), 100.0),
            cloud(RoadConfig(n_markings=2, heading_deg=130.0, curvature_rate_per_m2=2e-4, seed=8, **common), 100.0)]
    return train, test


def flops_per_point(net, in_channels: int, points: int) -> float:
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    net = net.eval()
    x = torch.rand(1, points, in_channels)
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        net(x)
    return counter.get_total_flops() / points


def score(preds, clouds):
    from crossdomain.metrics import segmentation_scores

    p = np.concatenate(preds)
    t = np.concatenate([c.fields["labels"] for c in clouds]).astype(np.int64)
    return segmentation_scores(p, t, num_classes=2)


def predict(net, info, clouds, device):
    from crossdomain.learn3d.features import feature_matrix
    from crossdomain.learn3d.predict import predict_labels

    out = []
    for c in clouds:
        f = feature_matrix(c.fields, info.features, what="test road", n=len(c))
        out.append(predict_labels(c.xyz, net, blocks=info.blocks, batch_size=8, device=device, features=f).labels)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--archs", default=",".join(ARCHS))
    ap.add_argument("--trained", default="dgpointnet,contextual")
    ap.add_argument("--width", type=float, default=0.125)
    ap.add_argument("--points", type=int, default=256)
    ap.add_argument("--block", type=float, default=4.0)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--speed-steps", type=int, default=10)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--lr", type=float, default=0.01)
    ap.add_argument("--ensemble", type=int, default=5)
    ap.add_argument("--ensemble-arch", default="dgcnn")
    ap.add_argument("--ensemble-steps", type=int, default=150)
    ap.add_argument("--threads", type=int, default=None, help="torch threads [default: the project's setting]")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--png", default="learn3d_archs.png")
    args = ap.parse_args()

    import torch

    from crossdomain.learn3d.config import BlockConfig, NetConfig, TrainConfig
    from crossdomain.learn3d.ensemble import Ensemble, train_ensemble
    from crossdomain.learn3d.net import parameter_count
    from crossdomain.learn3d.train import train_network
    from crossdomain.learn3d.weights import load_model

    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"machine: {load()}; torch threads {torch.get_num_threads()}; device {args.device}")
    train, test = roads()
    print(f"roads: train {[len(c) for c in train]} points, held out {[len(c) for c in test]} "
          f"(marking share {np.mean(np.concatenate([c.fields['labels'] for c in test])):.3f})")
    base = TrainConfig(net=NetConfig(k=16).scaled(args.width), blocks=BlockConfig(block_size_m=args.block, num_points=args.points),
                       epochs=1, steps_per_epoch=args.steps, batch_size=args.batch, lr=args.lr, features=("intensity",),
                       device=args.device, seed=0)
    base = replace(base, pointnet2=base.pointnet2.scaled(args.width), contextual=base.contextual.scaled(args.width))
    work = Path(tempfile.mkdtemp())
    rows = []
    print(f"\nper architecture: width {args.width}, {args.points} points per {args.block:g} m block, batch {args.batch}, "
          f"{args.steps} steps, lr {args.lr}, --features intensity")
    print(f"{'arch':<11} {'params':>9} {'FLOPs/pt':>10} {'train pts/s':>12} {'infer pts/s':>12} {'mIoU':>7} {'marking IoU':>12}",
          flush=True)
    trained = args.trained.split(",")
    for arch in args.archs.split(","):
        steps = args.steps if arch in trained else args.speed_steps
        cfg = replace(base, arch=arch, steps_per_epoch=steps)
        t0 = time.perf_counter()
        r = train_network(train, work / f"{arch}.pt", config=cfg, progress=False)
        train_s = time.perf_counter() - t0
        net, info = load_model(r.weights_path, device=args.device)
        t0 = time.perf_counter()
        preds = predict(net, info, test[:1], args.device)
        infer_s = time.perf_counter() - t0
        row = dict(arch=arch, params=parameter_count(net), steps=steps,
                   flops=flops_per_point(load_model(r.weights_path)[0], info.net.in_channels, args.points),
                   train_pps=steps * args.batch * args.points / train_s, infer_pps=len(test[0]) / infer_s,
                   miou=float("nan"), marking=float("nan"))
        if arch in trained:
            m = score(preds + predict(net, info, test[1:], args.device), test)
            row.update(miou=m["miou"], marking=m["per_class"]["1"]["iou"])
        rows.append(row)
        print(f"{arch:<11} {row['params']:>9,} {row['flops']:>10,.0f} {row['train_pps']:>12,.0f} {row['infer_pps']:>12,.0f} "
              f"{row['miou']:>7.3f} {row['marking']:>12.3f}  ({steps} steps)", flush=True)
    print(f"(inference over the first held-out road's {len(test[0]):,} points, each in four blocks; "
          "mIoU over both held-out roads)")

    n = args.ensemble
    cfg = replace(base, arch=args.ensemble_arch, ensemble=n, steps_per_epoch=args.ensemble_steps)
    print(f"\nbagging without replacement: {n} x {args.ensemble_arch}, {args.ensemble_steps} steps each on its 1/{n} "
          "of the training block cells")
    r = train_ensemble(train, work / "ens.pt", config=cfg, progress=False)
    members = [load_model(m.weights_path, device=args.device)[0] for m in r.members]
    _, info = load_model(r.weights_path)
    solo = [score(predict(m, info, test, args.device), test) for m in members]
    print(f"{'members':>7} {'acc road':>9} {'acc marking':>12} {'mean class acc':>15} {'marking IoU':>12}  "
          f"{'best single member among them (mean class acc)':>20}")
    curve = []
    for k in range(1, n + 1):
        m = score(predict(Ensemble(members[:k]).eval(), info, test, args.device), test)
        acc = [m["per_class"][c]["recall"] for c in ("0", "1")]
        best = max(s["mca"] for s in solo[:k])
        curve.append((k, acc[0], acc[1], m["mca"], m["per_class"]["1"]["iou"], best))
        print(f"{k:>7} {acc[0]:>9.3f} {acc[1]:>12.3f} {m['mca']:>15.3f} {m['per_class']['1']['iou']:>12.3f}  {best:>20.3f}",
              flush=True)
    if n >= 3:
        three, best3 = curve[2][3], curve[2][5]
        print(f"check: the ensemble of 3 ({three:.3f}) is at least as accurate as its best member ({best3:.3f}): "
              f"{'yes' if three >= best3 else 'NO'}")
    for row in rows:
        if row["arch"] in ("dgpointnet", "contextual") and row["arch"] in trained:
            print(f"check: {row['arch']} marking IoU {row['marking']:.3f} >= 0.8: {'yes' if row['marking'] >= 0.8 else 'NO'}")
    plot(rows, curve, args)
    print(f"\nmachine after: {load()}")


def plot(rows, curve, args) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    names = [r["arch"] for r in rows]
    ax[0].bar(names, [r["params"] / 1e3 for r in rows], color="tab:blue")
    ax[0].set_title("Model complexity (cf. the lane paper's Fig. 9)")
    ax[0].set_ylabel(f"parameters (thousands), width {args.width}")
    ax[1].bar(names, [1e6 / r["infer_pps"] for r in rows], color="tab:orange")
    ax[1].set_title("Inference time (cf. Fig. 10)")
    ax[1].set_ylabel("seconds per million points (CPU)")
    k = [c[0] for c in curve]
    ax[2].plot(k, [c[1] for c in curve], "o-", label="road")
    ax[2].plot(k, [c[2] for c in curve], "s-", label="marking")
    ax[2].plot(k, [c[3] for c in curve], "^-", label="mean")
    ax[2].set_title("Class accuracy vs ensembled models (cf. Fig. 11)")
    ax[2].set_xlabel(f"ensembled models ({args.ensemble_arch}, bagging without replacement)")
    ax[2].set_ylabel("class accuracy (held-out roads)")
    ax[2].set_xticks(k)
    ax[2].legend()
    for a in ax[:2]:
        a.tick_params(axis="x", rotation=30)
    fig.tight_layout()
    fig.savefig(args.png, dpi=110)
    print(f"wrote {args.png}")


if __name__ == "__main__":
    main()

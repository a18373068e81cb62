# The exploratory harness that produced docs/results/recipe_harness_*.{jsonl,txt} (a record of how the screening
# rows of docs/RECIPE.md were obtained, not part of the package). Run against the commit named in RECIPE.md, from a
# folder holding the rendered benchmark data, e.g.:
#   THREADS=1 PYTHONPATH=src python docs/results/recipe_harness.py scratch/bench12k --k 3 --epochs 4 --tag b_k3
# (--free last|all, --out_scale, --out_bias, --hidden_eps monkeypatch the SPD head for the head experiments).
"""Recipe experiments on cached frozen-prefix features (scratch, not the product)."""
import argparse, json, math, time, os, sys
from pathlib import Path
import numpy as np
import torch
import torch.nn.functional as F

from cov2pose.data.bop import BOPObjectDataset, load_model_points, load_models_info
from cov2pose.data.base import read_rgb
from cov2pose.data.transforms import image_to_tensor, resize_image, normalize_image
from cov2pose.models import build_model
from cov2pose.engine.backbone_split import BackboneSplit
from cov2pose.pose import TranslationNormalizer, geodesic_distance
from cov2pose.spd import MixedOptimizer
from cov2pose.pose.symmetry import symmetric_rotation_loss

torch.set_num_threads(int(os.environ.get("THREADS", "2")))


def records(root, split, obj, test):
    ds = BOPObjectDataset(root, split, obj, min_visib_fract=0.0 if test else 0.1)
    return ds._records


def cache_path(root, split, size, k):
    os_ = os.environ.get("TIMM_OUTPUT_STRIDE", "")
    return Path(root) / f".cache_{split}_{size[0]}x{size[1]}_k{k}{'_os' + os_ if os_ else ''}.pt"


def build_cache(root, split, size, k, model, split_obj):
    path = cache_path(root, split, size, k)
    if path.is_file():
        return torch.load(path)
    recs = records(root, split, 1, test=True)  # obj 1 is in every image
    paths = sorted({str(r.image_path) for r in recs})
    mean, std = model.backbone.mean, model.backbone.std
    feats = []
    t0 = time.time()
    with torch.no_grad():
        for i in range(0, len(paths), 64):
            batch = torch.stack([normalize_image(resize_image(image_to_tensor(read_rgb(p)), size), mean, std) for p in paths[i:i + 64]])
            feats.append(split_obj.prefix(batch).half().contiguous(memory_format=torch.contiguous_format))
            if i % 1280 == 0:
                print(f"cache {split} {i}/{len(paths)} {time.time()-t0:.0f}s", flush=True)
    data = {"paths": paths, "features": torch.cat(feats)}
    torch.save(data, path)
    print(f"cached {len(paths)} images in {time.time()-t0:.0f}s", flush=True)
    return data


def object_table(root, split, obj, test, index):
    recs = records(root, split, obj, test)
    rows = torch.tensor([index[str(r.image_path)] for r in recs])
    R = torch.tensor(np.stack([r.instance.R for r in recs]), dtype=torch.float32)
    t = torch.tensor(np.stack([r.instance.t for r in recs]), dtype=torch.float32)
    return rows, R, t


def add_s(R, t, Rg, tg, pts, sym):
    pred = pts @ R.mT + t[:, None]
    gt = pts @ Rg.mT + tg[:, None]
    if sym:
        return torch.cdist(gt, pred).min(-1).values.mean(-1)
    return (pred - gt).norm(dim=-1).mean(-1)


def z_symmetries(n=36):
    a = torch.arange(1, n) * (2 * math.pi / n)
    c, s = torch.cos(a), torch.sin(a)
    S = torch.zeros(n - 1, 3, 3)
    S[:, 0, 0], S[:, 0, 1], S[:, 1, 0], S[:, 1, 1], S[:, 2, 2] = c, -s, s, c, 1
    return S


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("root"); ap.add_argument("--obj", type=int, default=1)
    ap.add_argument("--size", type=int, nargs=2, default=[192, 256])
    ap.add_argument("--k", type=int, default=2)
    ap.add_argument("--head", default="spd")
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--bs", type=int, default=32)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--stiefel_lr", type=float, default=1e-2)
    ap.add_argument("--sched", default="cosine")
    ap.add_argument("--warmup", type=float, default=0.03)
    ap.add_argument("--wd", type=float, default=0.0)
    ap.add_argument("--max_train", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sym", action="store_true", help="symmetry-aware rotation loss (z axis)")
    ap.add_argument("--symmetric_eval", action="store_true")
    ap.add_argument("--extra", default="{}", help="json model config extras")
    ap.add_argument("--tag", default="")
    ap.add_argument("--hidden_eps", default=None)
    ap.add_argument("--dispersion", default=None)
    ap.add_argument("--stiefel_adam", action="store_true")
    ap.add_argument("--output_stride", default=None)
    ap.add_argument("--bias_mean", action="store_true", help="start the output BN bias at the mean training pose")
    ap.add_argument("--free", default="none", help="none|last|all: BiMap weights as plain (Euclidean) parameters")
    ap.add_argument("--out_scale", action="store_true", help="learned scalar log-scale on the SPD output")
    ap.add_argument("--out_bias", action="store_true", help="learned SPD bias B B^T added to the output")
    ap.add_argument("--out", default="/work/exp/scratch/results2.jsonl")
    args = ap.parse_args()
    if args.output_stride:
        os.environ["TIMM_OUTPUT_STRIDE"] = args.output_stride
    if args.stiefel_adam:
        os.environ["STIEFEL_ADAM"] = "1"
    if args.dispersion:
        os.environ["BN_DISPERSION"] = args.dispersion
    torch.manual_seed(args.seed)
    mcfg = {"backbone": "efficientnet_lite0", "pretrained": "imagenet-lite0", "input_size": list(args.size),
            "head": args.head, "head_dtype": "float64", **json.loads(args.extra)}
    model = build_model(mcfg)
    sp = BackboneSplit(model.backbone, args.k); sp.freeze_prefix()
    tr = build_cache(args.root, "train_pbr", args.size, args.k, model, sp)
    te = build_cache(args.root, "test", args.size, args.k, model, sp)
    tr_index = {p: i for i, p in enumerate(tr["paths"])}
    te_index = {p: i for i, p in enumerate(te["paths"])}
    rows, R, t = object_table(args.root, "train_pbr", args.obj, False, tr_index)
    g = np.random.default_rng(args.seed).permutation(len(rows))
    n_val = int(round(0.1 * len(rows)))
    val_i, train_i = torch.tensor(np.sort(g[:n_val])), torch.tensor(np.sort(g[n_val:]))
    if args.max_train:
        train_i = train_i[: args.max_train]
    norm = TranslationNormalizer().fit(t[train_i].numpy())
    tmin = torch.tensor(norm.t_min, dtype=torch.float32); trange = torch.tensor(norm.t_range, dtype=torch.float32)
    info = load_models_info(args.root)[args.obj]
    pts = torch.tensor(load_model_points(args.root, args.obj), dtype=torch.float32)
    pts = pts[torch.randperm(len(pts), generator=torch.Generator().manual_seed(0))[:1000]]
    diameter = float(info["diameter"])
    sym = args.symmetric_eval
    symS = z_symmetries() if args.sym else None

    if args.bias_mean:
        from cov2pose.pose import encode_pose
        from cov2pose.spd import logeig
        Rm = R[train_i].double().mean(0)
        U, _, Vh = torch.linalg.svd(Rm); Rmean = U @ torch.diag(torch.tensor([1, 1, torch.det(U @ Vh).sign()], dtype=torch.float64)) @ Vh
        tm = ((t[train_i] - tmin) / trange).double().mean(0)
        with torch.no_grad():
            model.head.output_norm.log_bias.copy_(logeig(encode_pose(Rmean, tm)))
        print("bias at mean pose", Rmean, tm)
    import torch.nn as nn
    layers = list(model.head.spdnet.bimap_layers) if hasattr(model.head, "spdnet") else []
    chosen = {"none": [], "last": layers[-1:], "all": layers}[args.free]
    for lay in chosen:
        w = lay.weight.detach().clone()
        del lay.weight
        lay.weight = nn.Parameter(w)
    if args.out_scale or args.out_bias:
        spdnet = model.head.spdnet
        spdnet.log_scale = nn.Parameter(torch.zeros((), dtype=torch.float64))
        spdnet.bias_factor = nn.Parameter(torch.zeros(4, 4, dtype=torch.float64)) if args.out_bias else None
        orig = spdnet.forward
        def fwd(x, orig=orig, spdnet=spdnet):
            y = orig(x) * spdnet.log_scale.exp()
            if spdnet.bias_factor is not None:
                Lb = torch.tril(spdnet.bias_factor)
                y = y + Lb @ Lb.mT
            return y
        spdnet.forward = fwd
    if args.hidden_eps:
        for lay in model.head.spdnet.reeig_layers[:-1]:
            lay.eps = float(args.hidden_eps)
    params = [p for m in sp.suffix_modules for p in m.parameters()] + list(model.head.parameters())
    for p in params:
        p.requires_grad_(True)
    opt = MixedOptimizer(params, lr=args.lr, stiefel_lr=args.stiefel_lr, weight_decay=args.wd)
    steps_per_epoch = math.ceil(len(train_i) / args.bs)
    total = steps_per_epoch * args.epochs
    base = [gr["lr"] for gr in opt.param_groups]
    plateau = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, factor=0.5, patience=4) if args.sched == "plateau" else None

    def set_lr(step):
        if args.sched == "cosine":
            w = max(1, int(args.warmup * total))
            f = step / w if step < w else 0.5 * (1 + math.cos(math.pi * (step - w) / max(1, total - w)))
            for gr, b in zip(opt.param_groups, base):
                gr["lr"] = b * f

    def forward(feats):
        x = sp.suffix(feats.float())
        return model.head(x)

    def loss_of(out, Rg, tg):
        tn = (tg - tmin) / trange
        parts = model.head.compute_loss(out, Rg, tn)
        if symS is not None:
            rot = symmetric_rotation_loss(out["R"], Rg, symS.to(out["R"].dtype))
            parts["loss"] = parts["loss"] - parts["rotation"] + rot
            parts["rotation"] = rot
        return parts

    def evaluate(feats_all, rws, Rg, tg):
        model.eval()
        errs, rots, trans = [], [], []
        with torch.no_grad():
            for i in range(0, len(rws), 128):
                out = forward(feats_all[rws[i:i + 128]])
                Rp = out["R"].float(); tp = out["t"].float() * trange + tmin
                errs.append(add_s(Rp, tp, Rg[i:i + 128], tg[i:i + 128], pts, sym))
                if symS is not None:
                    cand = Rg[i:i + 128, None] @ torch.cat([torch.eye(3)[None], symS])
                    rots.append(geodesic_distance(Rp[:, None], cand).min(-1).values)
                else:
                    rots.append(geodesic_distance(Rp, Rg[i:i + 128]))
                trans.append((tp - tg[i:i + 128]).norm(dim=-1))
        model.train(); sp.freeze_prefix()
        e, r, tt = torch.cat(errs), torch.cat(rots), torch.cat(trans)
        return {"adds": float((e < 0.1 * diameter).float().mean() * 100), "rot_mean": float(r.mean().rad2deg()),
                "rot_med": float(r.median().rad2deg()), "t_mean": float(tt.mean()), "t_med": float(tt.median())}

    feats = tr["features"]
    model.train(); sp.freeze_prefix()
    step = 0
    t0 = time.time()
    hist = []
    for epoch in range(args.epochs):
        perm = train_i[torch.randperm(len(train_i))]
        run = 0.0
        for b in range(steps_per_epoch):
            idx = perm[b * args.bs:(b + 1) * args.bs]
            set_lr(step)
            out = forward(feats[rows[idx]])
            parts = loss_of(out, R[idx], t[idx])
            opt.zero_grad(set_to_none=True)
            parts["loss"].backward()
            opt.step(); step += 1
            run += float(parts["rotation"])
        v = evaluate(feats, rows[val_i], R[val_i], t[val_i])
        if plateau is not None:
            plateau.step(v["rot_mean"])
        lifted = [round(l.last_lifted_fraction, 3) for l in model.reeig_layers]
        hist.append({"epoch": epoch, "train_rot": run / steps_per_epoch, **v})
        print(f"ep {epoch} {time.time()-t0:.0f}s train_rot {math.degrees(run/steps_per_epoch):.1f} val {v} lr {opt.param_groups[0]['lr']:.2e} {lifted}", flush=True)
    train_time = time.time() - t0
    trows, tR, tt = object_table(args.root, "test", args.obj, True, te_index)
    test = evaluate(te["features"], trows, tR, tt)
    print("TEST", test, flush=True)
    res = {"tag": args.tag, "args": vars(args), "train_time": train_time, "n_train": len(train_i), "test": test, "hist": hist}
    with open(args.out, "a") as f:
        f.write(json.dumps(res) + "\n")


if __name__ == "__main__":
    main()

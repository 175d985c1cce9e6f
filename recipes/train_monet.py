"""Train MONet (paper eq. 1) unsupervised on the object dataset. Reads top to bottom.

    python recipes/train_monet.py                       # the default run, ~30 min on one CPU thread
    python recipes/train_monet.py steps=200 out=runs/scratch/monet  # a quick one
    python recipes/train_monet.py model.recon=weighted  # any field of recipes/conf/perception/monet.yaml

The dataset's last ``holdout`` images are never trained on. Every ``log_every`` steps a progress line and the
loss terms go to TorchRL's CSV logger (``<out>/log/scalars/*.csv``); every ``eval_every`` steps the foreground
ARI of the masks on held-out images (the dataset's masks are used for this measurement only). Every
``ckpt_every`` steps ``<out>/checkpoint.pt`` is written atomically (model, optimiser, RNG, counters), and
rerunning the same command resumes from it after a kill. At the end ``<out>/monet.pt`` holds the weights
(``{"config", "model"}``, read by :func:`bbhgg.perception.load_monet`) and ``<out>/summary.json`` the figures.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.record.loggers.csv import CSVLogger

from bbhgg.perception import ObjectDataset
from bbhgg.perception._io import save_atomic, write_json_atomic
from bbhgg.perception._train import ResumableTraining, cosine_lr, optimiser_step
from bbhgg.perception.metrics import foreground_ari
from bbhgg.perception.monet import MONet, MONetConfig, images_to_float


def held_out_ari(net: MONet, images: torch.Tensor, masks: np.ndarray, batch: int = 64) -> float:
    """Mean foreground ARI of the net's masks on ``images`` (uint8 [N, H, W, 3]) against ``masks`` ([N, H, W])."""
    net.eval()
    scores = []
    for i in range(0, len(images), batch):
        m = net.masks(images_to_float(images[i:i + batch])).numpy()
        scores += [foreground_ari(masks[i + j], m[j]) for j in range(len(m))]
    net.train()
    return float(np.nanmean(scores))


@hydra.main(config_path="conf/perception", config_name="monet", version_base="1.3")
def main(cfg: DictConfig) -> None:
    torch.set_num_threads(cfg.threads)
    out = Path(hydra.utils.to_absolute_path(cfg.out))
    out.mkdir(parents=True, exist_ok=True)
    model_cfg = MONetConfig.from_dict(OmegaConf.to_container(cfg.model, resolve=True))

    # --- data: uint8 images in memory; the tail is held out ------------------------------------------------
    ds = ObjectDataset(hydra.utils.to_absolute_path(cfg.dataset))
    if not 0 < cfg.holdout < len(ds):
        raise SystemExit(f"holdout must be in (0, {len(ds)}), got {cfg.holdout}")
    n_train = len(ds) - cfg.holdout
    if ds.images.shape[1] != model_cfg.image_size:
        raise SystemExit(f"dataset images are {ds.images.shape[1]} px, model.image_size is {model_cfg.image_size}")
    images = torch.from_numpy(np.ascontiguousarray(ds.images[:n_train]))
    eval_images = torch.from_numpy(np.ascontiguousarray(ds.images[n_train:n_train + cfg.eval_images]))
    eval_masks = np.asarray(ds.masks[n_train:n_train + cfg.eval_images])

    # --- model, optimiser, random streams ------------------------------------------------------------------
    torch.manual_seed(cfg.seed)
    net = MONet(model_cfg)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    gen = torch.Generator().manual_seed(cfg.seed)
    fingerprint = {"model": model_cfg.to_dict(), "dataset_n": len(ds), "holdout": cfg.holdout, "seed": cfg.seed,
                   "batch_size": cfg.batch_size, "lr": cfg.lr}
    counters = {"step": 0, "wall_clock": 0.0, "images": 0}

    # --- resume --------------------------------------------------------------------------------------------
    ckpt = out / "checkpoint.pt"
    run = ResumableTraining("MONet", net, opt, gen, fingerprint, counters)
    if cfg.resume and run.resume(ckpt):
        print(f"resumed from {ckpt} at step {counters['step']}", flush=True)
    logger = CSVLogger(exp_name="log", log_dir=str(out))
    write_json_atomic({"config": OmegaConf.to_container(cfg, resolve=True), "fingerprint": fingerprint},
                      out / "config.json")

    # --- training ------------------------------------------------------------------------------------------
    t_start = time.perf_counter() - counters["wall_clock"]
    t_log, running = time.perf_counter(), []
    ari = float("nan")
    while counters["step"] < cfg.steps:
        step = counters["step"]
        idx = torch.randint(n_train, (cfg.batch_size,), generator=gen)
        terms = net.loss(images_to_float(images[idx]))
        grad_norm = optimiser_step(terms["loss"], net, opt, cosine_lr(step, cfg.steps, cfg.lr, cfg.lr_final),
                                   cfg.grad_clip, counters)
        if grad_norm is None:                                                  # a non-finite loss, skipped
            continue
        counters["step"] += 1
        counters["images"] += cfg.batch_size
        step = counters["step"]
        running.append([float(terms[k].detach()) for k in ("loss", "nll", "kl_latent", "kl_mask")] + [float(grad_norm)])

        if step % cfg.log_every == 0 or step == cfg.steps:
            mean = np.mean(running, axis=0)
            running = []
            rate = cfg.log_every * cfg.batch_size / max(time.perf_counter() - t_log, 1e-9)
            t_log = time.perf_counter()
            counters["wall_clock"] = time.perf_counter() - t_start
            for k, v in zip(("loss", "nll", "kl_latent", "kl_mask", "grad_norm"), mean):
                logger.log_scalar(f"train/{k}", float(v), step=step)
            logger.log_scalar("time/wall_clock", counters["wall_clock"], step=step)
            if step % cfg.eval_every == 0 or step == cfg.steps:
                ari = held_out_ari(net, eval_images, eval_masks)
                logger.log_scalar("eval/fg_ari", ari, step=step)
            left = (cfg.steps - step) * cfg.batch_size / rate
            print(f"[monet] step {step}/{cfg.steps} | loss {mean[0]:.0f} (nll {mean[1]:.0f} kl_z {mean[2]:.1f} "
                  f"kl_m {mean[3]:.1f}) | fg-ARI {ari:.3f} | {rate:.0f} img/s | "
                  f"{counters['wall_clock'] / 60:.1f} min, ~{left / 60:.0f} min left", flush=True)

        if step % cfg.ckpt_every == 0 or step == cfg.steps:
            counters["wall_clock"] = time.perf_counter() - t_start
            run.save(ckpt)

    # --- result --------------------------------------------------------------------------------------------
    save_atomic({"config": model_cfg.to_dict(), "model": net.state_dict()}, out / "monet.pt")
    if np.isnan(ari):
        ari = held_out_ari(net, eval_images, eval_masks)
    summary = {"steps": counters["step"], "images": counters["images"], "wall_clock_s": counters["wall_clock"],
               "fg_ari_heldout": ari, "eval_images": cfg.eval_images, "threads": cfg.threads}
    write_json_atomic(summary, out / "summary.json")
    print(json.dumps(summary), flush=True)


if __name__ == "__main__":
    main()

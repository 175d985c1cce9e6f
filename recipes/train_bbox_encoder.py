"""Train the BboxEncoder (paper eq. 7-10) against a trained MONet's masks. Reads top to bottom.

    python recipes/train_bbox_encoder.py                        # after recipes/train_monet.py; ~35 min, one thread
    python recipes/train_bbox_encoder.py steps=100 out=runs/scratch/bbox   # a quick one
    python recipes/train_bbox_encoder.py pc_start=null          # any field of recipes/conf/perception/bbox_encoder.yaml
    python recipes/train_bbox_encoder.py dataset=.cache/datasets/objects64_edge model.input_pad=4 \
        out=.cache/perception/bbox_edge                          # the edge fix (docs/perception.md)
    python recipes/train_bbox_encoder.py init=<out>/bbox_encoder.pt steps=2000 ...   # fine-tune a trained one

First MONet runs once over the dataset's first ``n_images`` images and its masks are stored as uint8 in
``<out>/masks.npy`` (resumable; rejected if the MONet weights changed). Then the encoder trains with the
background term from ``bg_start`` and the perceptual cycle-consistency loss from ``pc_start``. Progress lines
and the loss terms go to TorchRL's CSV logger (``<out>/log/scalars/*.csv``); every ``eval_every`` steps the box
quality on held-out images (the dataset's saved boxes: evaluation only, never a training signal); every
``ckpt_every`` steps an atomic ``<out>/checkpoint.pt``, so rerunning the same command resumes after a kill.
The dataset's identity (its ``progress.json`` arguments) is kept in ``<out>/masks_dataset.json`` and, for a
dataset that deviates from Table I, in the resume fingerprint, so masks or a checkpoint of one dataset are never
trained on with the images of another (an ``out`` written before this check is taken to hold Table I masks).
At the end ``<out>/bbox_encoder.pt`` (``{"config", "model"}``, read by
:func:`bbhgg.perception.load_bbox_encoder` and :class:`bbhgg.transforms.BboxEncoderTransform`) and
``<out>/summary.json``.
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

from bbhgg.perception import ObjectDataset, load_monet
from bbhgg.perception._io import save_atomic, write_json_atomic
from bbhgg.perception._train import ResumableTraining, cosine_lr, optimiser_step
from bbhgg.perception.bbox_encoder import BboxEncoder, BboxEncoderConfig, load_bbox_encoder
from bbhgg.perception.masks import file_sha256, prepare_masks
from bbhgg.perception.metrics import box_quality
from bbhgg.perception.monet import images_to_float


def held_out_quality(enc: BboxEncoder, images: torch.Tensor, boxes: np.ndarray, present: np.ndarray) -> dict:
    """Box quality of the encoder on ``images`` against the dataset's saved boxes (evaluation only)."""
    enc.eval()
    with torch.no_grad():
        out = [enc.encode(images_to_float(images[i:i + 128])) for i in range(0, len(images), 128)]
    enc.train()
    pb, pp = torch.cat([o[0] for o in out]).numpy(), torch.cat([o[1] for o in out]).numpy()
    return box_quality(pb, pp, boxes, present, image_size=enc.cfg.image_size)


#: the config fields that shape the weights (an ``init`` encoder must agree on them; the loss settings may differ)
_ARCHITECTURE = ("slots", "channels", "hidden", "image_size", "input_pad")


@hydra.main(config_path="conf/perception", config_name="bbox_encoder", version_base="1.3")
def main(cfg: DictConfig) -> None:
    torch.set_num_threads(cfg.threads)
    out = Path(hydra.utils.to_absolute_path(cfg.out))
    out.mkdir(parents=True, exist_ok=True)
    try:
        model_cfg = BboxEncoderConfig.from_dict(OmegaConf.to_container(cfg.model, resolve=True))
    except (TypeError, ValueError) as e:
        raise SystemExit(f"model: {e}") from None

    # --- data: the dataset's first n_images images and MONet's masks of them (computed once) ----------------
    ds = ObjectDataset(hydra.utils.to_absolute_path(cfg.dataset))
    if cfg.n_images + cfg.holdout > len(ds):
        raise SystemExit(f"n_images + holdout = {cfg.n_images + cfg.holdout} exceeds the dataset's {len(ds)} images")
    monet_path = Path(hydra.utils.to_absolute_path(cfg.monet))
    try:
        monet = load_monet(monet_path)
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(str(e)) from None
    monet_sha = file_sha256(monet_path)
    dataset_id = {k: v for k, v in ds.meta.items() if k != "done"}
    deviates = set(dataset_id) - {"n", "seed", "size"}                 # the edge options (not Table I)
    tag = out / "masks_dataset.json"
    if tag.exists():
        held = json.loads(tag.read_text())["dataset"]
        if held != dataset_id:
            raise SystemExit(f"{out} holds MONet masks of the dataset {held}, not of {cfg.dataset} ({dataset_id}); "
                             "use another out=")
    elif (out / "masks.json").exists():
        if deviates:
            raise SystemExit(f"{out} holds MONet masks of a Table I dataset (written before datasets were "
                             f"recorded), not of {cfg.dataset} ({dataset_id}); use another out=")
    else:
        write_json_atomic({"dataset": dataset_id}, tag)
    t0 = time.perf_counter()
    store = prepare_masks(monet, ds.images[:cfg.n_images], out, monet_sha=monet_sha, batch=cfg.mask_batch)
    t_masks = time.perf_counter() - t0
    del monet
    images = torch.from_numpy(np.ascontiguousarray(ds.images[:cfg.n_images]))
    masks = torch.from_numpy(np.ascontiguousarray(store.masks))                    # uint8, [N, K + 1, H, W]
    # MONet's background is the slot of sigma_bg (slot 0) when it trained as meant; if another slot took the
    # background (the largest mean mask), swap it to 0 and say so
    area = masks[:1024].float().mean((0, 2, 3)) / 255.0
    bg_slot = int(area.argmax())
    print(f"MONet mean mask area per slot: {[round(float(a), 3) for a in area]}", flush=True)
    if bg_slot != 0:
        order = [bg_slot] + [k for k in range(masks.shape[1]) if k != bg_slot]
        print(f"warning: MONet's background is slot {bg_slot}; masks reordered to {order}", flush=True)
        masks = masks[:, order].contiguous()
    tail = slice(len(ds) - cfg.holdout, len(ds) - cfg.holdout + cfg.eval_images)
    eval_images = torch.from_numpy(np.ascontiguousarray(ds.images[tail]))
    eval_boxes, eval_present = np.asarray(ds.boxes[tail]), np.asarray(ds.present[tail])
    # the background colour for the PC edit: mean colour under MONet's background mask
    w = masks[:256, 0].float().div(255.0).unsqueeze(1)
    background = (images_to_float(images[:256]) * w).sum((0, 2, 3)) / w.sum((0, 2, 3))

    # --- model, optimiser, random streams ------------------------------------------------------------------
    torch.manual_seed(cfg.seed)
    enc = BboxEncoder(model_cfg)
    init = cfg.get("init")
    if init:                                       # fine-tune: start from a trained encoder of the same sizes
        init_path = Path(hydra.utils.to_absolute_path(init))
        try:
            start = load_bbox_encoder(init_path)
        except (FileNotFoundError, ValueError) as e:
            raise SystemExit(f"init: {e}") from None
        sizes = {k: v for k, v in start.cfg.to_dict().items() if k in _ARCHITECTURE}
        if sizes != {k: v for k, v in model_cfg.to_dict().items() if k in _ARCHITECTURE}:
            raise SystemExit(f"init: {init_path} has the sizes {sizes}, not this run's model sizes")
        enc.load_state_dict(start.state_dict())
    opt = torch.optim.Adam(enc.parameters(), lr=cfg.lr)
    gen = torch.Generator().manual_seed(cfg.seed)
    fingerprint = {"model": model_cfg.to_dict(), "monet_sha": monet_sha, "n_images": cfg.n_images,
                   "seed": cfg.seed, "batch_size": cfg.batch_size, "lr": cfg.lr, "bg_start": cfg.bg_start,
                   "pc_start": cfg.pc_start}
    if init:                                       # absent for a run from scratch: older fingerprints still match
        fingerprint["init_sha"] = file_sha256(init_path)
    if deviates:                                   # Table I runs keep the fingerprint they were started with
        fingerprint["dataset"] = dataset_id
    counters = {"step": 0, "wall_clock": 0.0, "images": 0, "mask_seconds": 0.0}
    counters["mask_seconds"] = t_masks

    # --- resume --------------------------------------------------------------------------------------------
    ckpt = out / "checkpoint.pt"
    run = ResumableTraining("BboxEncoder", enc, opt, gen, fingerprint, counters)
    if cfg.resume and run.resume(ckpt):
        counters["mask_seconds"] = max(counters["mask_seconds"], t_masks)    # this call's mask pass, if it ran one
        print(f"resumed from {ckpt} at step {counters['step']}", flush=True)
    logger = CSVLogger(exp_name="log", log_dir=str(out))
    write_json_atomic({"config": OmegaConf.to_container(cfg, resolve=True), "fingerprint": fingerprint},
                      out / "config.json")

    # --- training ------------------------------------------------------------------------------------------
    t_start = time.perf_counter() - counters["wall_clock"]
    t_log, running, quality = time.perf_counter(), [], {}
    names = ("loss", "fg", "bg", "kl", "pc")
    while counters["step"] < cfg.steps:
        step = counters["step"]
        idx = torch.randint(len(images), (cfg.batch_size,), generator=gen)
        terms = enc.loss(images_to_float(images[idx]), masks[idx].float().div_(255.0), step,
                         bg_start=cfg.bg_start, pc_start=cfg.pc_start, background=background)
        if optimiser_step(terms["loss"], enc, opt, cosine_lr(step, cfg.steps, cfg.lr, cfg.lr_final),
                          cfg.grad_clip, counters) is None:                   # a non-finite loss, skipped
            continue
        counters["step"] = step = step + 1
        counters["images"] += cfg.batch_size
        running.append([float(terms[k].detach()) for k in names])

        if step % cfg.log_every == 0 or step == cfg.steps:
            mean = np.mean(running, axis=0)
            running = []
            rate = cfg.log_every * cfg.batch_size / max(time.perf_counter() - t_log, 1e-9)
            t_log = time.perf_counter()
            counters["wall_clock"] = time.perf_counter() - t_start
            for k, v in zip(names, mean):
                logger.log_scalar(f"train/{k}", float(v), step=step)
            logger.log_scalar("time/wall_clock", counters["wall_clock"], step=step)
            if step % cfg.eval_every == 0 or step == cfg.steps:
                quality = held_out_quality(enc, eval_images, eval_boxes, eval_present)
                for k in ("center_error_px", "half_size_error_px", "iou", "presence_f1"):
                    logger.log_scalar(f"eval/{k}", quality[k], step=step)
            q = (f"centre {quality['center_error_px']:.2f} px IoU {quality['iou']:.3f} F1 {quality['presence_f1']:.3f}"
                 if quality else "eval -")
            left = (cfg.steps - step) * cfg.batch_size / rate
            print(f"[bbox] step {step}/{cfg.steps} | loss {mean[0]:.0f} (fg {mean[1]:.0f} bg {mean[2]:.0f} "
                  f"kl {mean[3]:.1f} pc {mean[4]:.2f}) | {q} | {rate:.0f} img/s | "
                  f"{counters['wall_clock'] / 60:.1f} min, ~{left / 60:.0f} min left", flush=True)

        if step % cfg.ckpt_every == 0 or step == cfg.steps:
            counters["wall_clock"] = time.perf_counter() - t_start
            run.save(ckpt)

    # --- result --------------------------------------------------------------------------------------------
    save_atomic({"config": model_cfg.to_dict(), "model": enc.state_dict()}, out / "bbox_encoder.pt")
    if not quality:
        quality = held_out_quality(enc, eval_images, eval_boxes, eval_present)
    summary = {"steps": counters["step"], "images": counters["images"], "wall_clock_s": counters["wall_clock"],
               "mask_seconds": counters["mask_seconds"], "threads": cfg.threads, "monet_background_slot": bg_slot,
               "monet_mask_area": [float(a) for a in area], "heldout": quality}
    if init:                                       # a fine-tune: its start's training time counts too
        start_summary = init_path.parent / "summary.json"
        before = json.loads(start_summary.read_text()) if start_summary.exists() else {}
        summary["init"] = str(init)
        summary["init_wall_clock_s"] = before.get("wall_clock_s_total", before.get("wall_clock_s", float("nan")))
        summary["wall_clock_s_total"] = summary["wall_clock_s"] + summary["init_wall_clock_s"]
    write_json_atomic(summary, out / "summary.json")
    print(json.dumps(summary), flush=True)


if __name__ == "__main__":
    main()

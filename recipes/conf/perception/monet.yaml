# MONet on the object dataset (paper Sec. III-A, eq. 1):  python recipes/train_monet.py [steps=7000] [out=...]
dataset: .cache/datasets/objects64   # recipes/generate_dataset.py writes it
holdout: 1280          # the dataset's last images: never trained on (evaluation: benchmarks/perception_quality.py)
out: .cache/perception/monet         # git-ignored; checkpoint.pt (resume), monet.pt (final weights), log/ (CSV)
seed: 1
threads: 1
steps: 5500
batch_size: 16
lr: 0.0006             # Adam (the authors: RMSprop 1e-4, batch 32, 16 000 steps on a GPU)
lr_final: 0.1          # cosine decay of the learning rate to lr * lr_final at the last step
grad_clip: 100000.0    # on the global gradient norm (the summed-pixel loss has norms ~1e4): only spikes; null: off
ckpt_every: 250        # steps between atomic checkpoints (about a minute)
log_every: 50
eval_every: 500        # steps between foreground ARIs on eval_images held-out images (dataset masks: evaluation only)
eval_images: 256
resume: true
model:                 # bbhgg.perception.monet.MONetConfig (SMALL); see its docstring for why this size
  slots: 6
  attention_channels: [16, 32, 32, 64]
  attention_stride: 2
  encoder_channels: [32, 32, 64]
  encoder_hidden: 128
  decoder_channels: 16
  vae_stride: 2
  norm: instance       # the authors: batch (BatchNorm); instance behaves the same in training and eval
  latent: 6
  beta: 8.0
  gamma: 5.0
  sigma_bg: 0.09
  sigma_fg: 0.11
  recon: weighted       # the authors: -sum_k m_k log N (eq. 1 as written, "mixture", collapsed to slot 0 here)
  image_size: 64
hydra:
  run:
    dir: ${out}/.hydra
  output_subdir: null
  job:
    chdir: false

# The BboxEncoder against MONet's masks (paper Sec. V-B3, eq. 7-10):  python recipes/train_bbox_encoder.py [steps=...]
dataset: .cache/datasets/objects64           # recipes/generate_dataset.py writes it; another one needs another out=
monet: .cache/perception/monet/monet.pt      # recipes/train_monet.py writes it
n_images: 19200        # the dataset's first images (as the authors); MONet's masks of them are stored once
holdout: 1280          # the dataset's last images: never trained on (the same tail MONet never saw)
out: .cache/perception/bbox                  # git-ignored: masks.npy (uint8), checkpoint.pt, bbox_encoder.pt, log/
seed: 1
threads: 1
steps: 9000
batch_size: 32
lr: 0.001              # Adam (the authors: RMSprop 1e-4, batch 16)
lr_final: 0.05         # cosine decay of the learning rate to lr * lr_final at the last step
bg_start: 300          # alpha of eq. 7 switches on here (the authors: step 8000 of ~600 000)
pc_start: 4500         # beta (the PC loss, eq. 8-10) switches on here (the authors: step 18 000); null: never
grad_clip: 100000.0
ckpt_every: 250
log_every: 50
eval_every: 500        # held-out box quality against the dataset's saved boxes (evaluation only)
eval_images: 512
mask_batch: 64
resume: true
init: null             # a bbox_encoder.pt of the same sizes to start from (fine-tuning); its SHA-256 joins the fingerprint
model:                 # bbhgg.perception.bbox_encoder.BboxEncoderConfig (SMALL_BBOX)
  slots: 5
  channels: [32, 32, 32]
  hidden: 128
  image_size: 64
  glimpse: 32
  sigma: 0.15
  pres_prior: 0.1
  tau: 2.5
  bg_weight: 0.2
  pc_weight: 1000.0
  pc_jitter: 0.02
  input_pad: 0         # replicate padding before the valid convs; 0 never sees row/column 63; 4 sees all
hydra:
  run:
    dir: ${out}/.hydra
  output_subdir: null
  job:
    chdir: false

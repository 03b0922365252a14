# Stage 4 (tried, not shipped, models/README.md): fine-tune the stage-3 model on 2500 more new frames (seed 3).
# The weights start from train.init (the stage-3 release, see models/README.md); optimizer,
# schedule and step count start afresh:
#   sc-ros train --config config/train/r18_cpu_finetune2.yaml
model:
  backbone: resnet18
  class_names: [Car]
  input_width: 640
  input_height: 192
  kernel: aspect
  keypoints: four
  right_heads: false
data:
  source: synth
  seed: 3               # frames unseen by stages 1-3 (seeds 0 and 2)
  frames: 2500
  render_width: 621
  render_height: 188
  val_frames: 48
  cache: true
augment:
  flip_swap: 0.5
  scale_prob: 0.5
  scale_min: 0.8
  scale_max: 1.2
train:
  init: runs/base/r18_stage3.pt
  epochs: 3             # 1875 steps of batch 4
  lr_decay_epoch: 2.4   # lr x0.1 from step 1500
  batch_size: 4
  lr: 1.5e-4
  loss_weighting: uncertainty
  precision: auto
  threads: 2
  num_workers: 0
  log_every: 25
  checkpoint_every: 250
  val_every: 625
out_dir: runs/r18_finetune2

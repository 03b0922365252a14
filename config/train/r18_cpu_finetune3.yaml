# Stage 5 (stopped at step 2000, its weights started stage 6; models/README.md): fine-tune the stage-4 weights on 2500 more new frames (seed 4).
# The weights start from train.init (stage 4, runs/r18_finetune2/model.pt, see models/README.md); optimizer,
# schedule and step count start afresh:
#   sc-ros train --config config/train/r18_cpu_finetune3.yaml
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
  seed: 4               # frames unseen by stages 1-4 (seeds 0, 2, 3)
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
  init: runs/base/r18_stage4.pt
  epochs: 6             # 3750 steps of batch 4
  lr_decay_epoch: 5     # lr x0.1 from step 3125
  batch_size: 4
  lr: 1.5e-4
  loss_weighting: uncertainty
  precision: auto
  threads: 2
  num_workers: 0
  log_every: 25
  checkpoint_every: 250
  val_every: 625
out_dir: runs/r18_finetune3

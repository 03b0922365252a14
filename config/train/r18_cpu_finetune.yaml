# Fine-tune the shipped model on 2500 new synthetic frames (data seed 2), 2 cores, bf16.
# The weights start from train.init (the release before this run, commit 9e35d8a); optimizer,
# schedule and step count start afresh:
#   mkdir -p runs/base && git show 9e35d8a:models/stereo_centernet_r18_synth.pt > runs/base/r18_6875.pt
#   sc-ros train --config config/train/r18_cpu_finetune.yaml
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
  seed: 2               # frames unseen by the shipped model (it was trained on seed 0)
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
  init: runs/base/r18_6875.pt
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
out_dir: runs/r18_finetune

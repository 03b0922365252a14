# Aspect-ratio kernel ablation (paper, "Ablation Studies"): two short from-scratch runs on the
# 2-core CPU that differ only in model.kernel. A budget comparison (750 steps each), not a
# converged result:
#   sc-ros train --config config/train/r18_kernel_ablation.yaml --out runs/kernel_aspect
#   sc-ros train --config config/train/r18_kernel_ablation.yaml --out runs/kernel_radius model.kernel=radius
# models/kernel_ablation.sh runs both and evaluates them on the held-out val set.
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
  seed: 0
  frames: 1000
  render_width: 621
  render_height: 188
  val_frames: 0
  cache: true
augment:
  flip_swap: 0.5
  scale_prob: 0.5
  scale_min: 0.8
  scale_max: 1.2
train:
  epochs: 3             # 750 steps of batch 4
  lr_decay_epoch: 2.6   # x0.1 for the last 100 steps
  batch_size: 4
  lr: 1.5e-4
  loss_weighting: uncertainty
  precision: auto
  threads: 2
  num_workers: 0
  log_every: 25
  checkpoint_every: 300
  val_every: 0
out_dir: runs/kernel_aspect

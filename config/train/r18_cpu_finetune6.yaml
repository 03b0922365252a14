# Stage 8 (tried, not shipped: val / tuning AP_3D 47.15 / 43.14 vs stage 6's 47.21 / 46.36;
# models/README.md): fine-tune the stage-6 weights with a squared-error dimension loss,
# weighted up. Error analysis of stage 6 (val set): true dimensions fed to solve + alignment
# would give AP_3D@0.7 Mod 57.5 instead of 46.8, and the stage-6 head predicts car length at
# the prior (estimate std 0.03 m vs 0.40 m, correlation 0.11): the L1 head sits at the median.
# Fixed weights: stage 6's learned uncertainty weights exp(-s) (about 1.0-1.4 per term), the
# dimension term 3.0 (squared error). Lower learning rate than stage 7 (1.5e-4 lost 1.6 AP).
# Weights from train.init: stage 6, runs/r18_finetune4/model.pt copied to runs/base/r18_stage6.pt:
#   sc-ros train --config config/train/r18_cpu_finetune6.yaml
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
  seed: 8               # frames unseen by stages 1-7 (seeds 0, 2-5, 7; 6 and 8+1 validation)
  frames: 3000
  render_width: 621
  render_height: 188
  render_from: [1242, 375]
  val_frames: 48
  cache: true
augment:
  flip_swap: 0.5
  scale_prob: 0.5
  scale_min: 0.8
  scale_max: 1.2
train:
  init: runs/base/r18_stage6.pt
  epochs: 5.3333334     # 4000 steps of batch 4
  lr_decay_epoch: 4.6666667  # lr x0.1 from step 3500
  batch_size: 4
  lr: 7.5e-5
  loss_weighting: fixed
  dim_loss: l2
  fixed_weights: {hm: 1.35, reg: 1.38, wh: 1.28, lr: 1.38, wr: 1.01, rot: 1.16, dim: 3.0, vhm: 1.15, vreg: 1.38, c2v: 1.0}
  precision: auto
  threads: 2
  num_workers: 0
  log_every: 25
  checkpoint_every: 250
  val_every: 0
out_dir: runs/r18_finetune6

# Stage 6 (models/README.md): fine-tune on 2500 new frames (seed 5) rendered at the KITTI camera's
# full size and area-reduced to 621x188, the way the pipeline reduces a 1242x375 camera image
# (data.render_from). Frames rendered directly at 621x188 have hard edges that reduced camera
# images never show. Weights from train.init: stage 5 (config/train/r18_cpu_finetune3.yaml)
# stopped at its step 2000, runs/r18_finetune3/last.pt copied to runs/base/r18_stage5_2000.pt:
#   sc-ros train --config config/train/r18_cpu_finetune4.yaml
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
  seed: 5               # frames unseen by stages 1-5 (seeds 0, 2, 3, 4)
  frames: 2500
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
  init: runs/base/r18_stage5_2000.pt
  epochs: 4             # 2500 steps of batch 4
  lr_decay_epoch: 3.4   # lr x0.1 from step 2125
  batch_size: 4
  lr: 1.5e-4
  loss_weighting: uncertainty
  precision: auto
  threads: 2
  num_workers: 0
  log_every: 25
  checkpoint_every: 250
  val_every: 625
out_dir: runs/r18_finetune4

# Stage 7 (tried, not shipped, models/README.md): fine-tune the stage-6 weights on 2000 new frames (seed 7) rendered at the camera's
# full size and area-reduced to 621x188, the way the pipeline reduces a 1242x375 camera image
# (data.render_from). Frames rendered directly at 621x188 have hard edges that reduced camera
# images never show. Weights from train.init: stage 6 (config/train/r18_cpu_finetune4.yaml),
# runs/r18_finetune4/model.pt copied to runs/base/r18_stage6.pt:
#   sc-ros train --config config/train/r18_cpu_finetune5.yaml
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
  seed: 7               # frames unseen by stages 1-6 (seeds 0, 2-5; 6 is stage 6's validation)
  frames: 2000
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
  epochs: 3             # 1500 steps of batch 4
  lr_decay_epoch: 2.5   # lr x0.1 from step 1250
  batch_size: 4
  lr: 1.5e-4
  loss_weighting: uncertainty
  precision: auto
  threads: 2
  num_workers: 0
  log_every: 25
  checkpoint_every: 250
  val_every: 625
out_dir: runs/r18_finetune5

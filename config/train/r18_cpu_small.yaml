# ResNet-18 + KFPN on the synthetic generator, reduced resolution, for a CPU with 2 cores.
# About 1-1.5 h on 2 cores with bf16 (AMX) autocast; several times longer in fp32.
#   sc-ros train --config config/train/r18_cpu_small.yaml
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
  frames: 2500          # distinct frames per epoch (frame i of a seed is always the same)
  render_width: 621     # KITTI's 1242x375 camera at half size, padded to 640x192
  render_height: 188
  val_frames: 48
  cache: true          # ~1.8 GB: render each frame once, not once per epoch
augment:
  flip_swap: 0.5
  scale_prob: 0.5
  scale_min: 0.8
  scale_max: 1.2
train:
  epochs: 6             # 3750 steps of batch 4; lr x0.1 at epoch 5 (40/45 of the schedule)
  batch_size: 4
  lr: 1.5e-4
  loss_weighting: uncertainty
  precision: auto       # bf16 autocast + channels_last where the CPU has bf16 units
  threads: 2
  num_workers: 0        # 2 cores: a worker process rendering frames preempts a compute thread and
                        # stalls both (2.3 s/step measured; ~1.1 s compute alone); frames cached after epoch 1
  log_every: 25
  checkpoint_every: 250
  val_every: 500
out_dir: runs/r18_cpu_small

# Issue 16: one model for any calibrated rig and three classes (Car, Pedestrian, Cyclist).
# Fine-tunes the stage-6 network of the shipped Car model (models/stereo_centernet_r18_synth.pt
# at commit 018c86d; its refiner is not used) on rig-randomised frames (sc_ros.data.rigs:
# size, fx 350-1500 px, baseline 0.06-0.60 m, principal point, camera height 0.8-2.2 m, pitch),
# every frame resampled to the training focal length 360.77 px (KITTI's fx at half size, the
# focal the stage-6 network was trained at) and cut to a random 640x192 window.
# Heads: the centre heatmap grows from 1 to 3 channels; Pedestrian and Cyclist start as copies
# of the Car channel (sc_ros.model.checkpoint.adapt_class_channels), every other head is
# class-agnostic and kept. From stage 3 the L-R head regresses the disparity a 0.54 m rig would
# see (disparity_baseline_m; the decode scales it by the rig's b / 0.54): stages 1-2 regressed raw
# disparity and drifted to the mean baseline (-2.5 network px on KITTI, +0.8 px on a 0.12 m rig).
#   sc-ros train --config config/train/r18_rigs3.yaml --quiet
# resume (models/README.md): sc-ros train --resume /work/runs/r18_rigs3/last.pt --quiet
model:
  backbone: resnet18
  class_names: [Car, Pedestrian, Cyclist]
  input_width: 640
  input_height: 192
  kernel: aspect
  keypoints: four
  right_heads: false
  disparity_baseline_m: 0.54   # L-R head in KITTI-baseline units on every rig (ModelConfig; from stage 3)
data:
  source: synth
  rig: random
  focal_px: 360.76885
  seed: 21              # unseen by every earlier stage (0, 2-5, 7, 8, 11; 6/9/1 validation)
  frames: 1500
  val_frames: 24
  cache: true
augment:
  flip_swap: 0.5
  scale_prob: 0.5
  scale_min: 0.8
  scale_max: 1.2
train:
  init: models/stereo_centernet_r18_synth.pt
  epochs: 16            # 6000 steps of batch 4
  lr_decay_epoch: 14    # lr x0.1 from step 5250
  batch_size: 4
  lr: 1.5e-4
  precision: auto
  threads: 2
  num_workers: 0
  log_every: 25
  checkpoint_every: 200
  val_every: 0
out_dir: /work/runs/r18_rigs3

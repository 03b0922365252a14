# ResNet-18 at the paper's resolution on the synthetic generator (for a GPU, or a long CPU run).
model:
  backbone: resnet18
  class_names: [Car, Pedestrian, Cyclist]
  input_width: 1280
  input_height: 384
data:
  source: synth
  seed: 0
  frames: 8000
  render_width: 1242
  render_height: 375
  val_frames: 100
train:
  epochs: 45
  lr_decay_epoch: 40
  batch_size: 16
  lr: 1.5e-4
  precision: auto
  num_workers: 6
  log_every: 50
  checkpoint_every: 2000
  val_every: 2000
out_dir: runs/r18_synth_full

# The paper's DLA-34 (+ deformable convolutions) setting: KITTI, 1280x384, batch 8, 45
# epochs, lr x0.1 at epoch 40. Meant for a GPU: on a CPU one step of batch 8 at this size
# takes tens of seconds (see the network benchmark).
#   sc-ros train --config config/train/dla34_paper.yaml data.kitti_root=/path/to/kitti/object \
#       --pretrained /path/to/dla34-ba72cf86.pth
model:
  backbone: dla34
  class_names: [Car]
  input_width: 1280
  input_height: 384
data:
  source: kitti
  kitti_root: null
  split: train
  val_split: val
train:
  epochs: 45
  lr_decay_epoch: 40
  batch_size: 8
  lr: 1.5e-4
  loss_weighting: uncertainty
  precision: auto
  num_workers: 6
  log_every: 50
  checkpoint_every: 2000
  val_every: 0
out_dir: runs/dla34_paper

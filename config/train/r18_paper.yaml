# The paper's ResNet-18 setting: KITTI, 1280x384, batch 16, AdamW 1.5e-4, 45 epochs,
# lr x0.1 at epoch 40, ImageNet initialisation (give a local file: --pretrained PATH).
#   sc-ros train --config config/train/r18_paper.yaml data.kitti_root=/path/to/kitti/object \
#       --pretrained /path/to/resnet18-f37072fd.pth
# Multi-GPU: torchrun --nproc_per_node=N -m sc_ros.cli train ... (batch_size is per process).
model:
  backbone: resnet18
  class_names: [Car]
  input_width: 1280
  input_height: 384
data:
  source: kitti
  kitti_root: null      # required: folder with training/{image_2,image_3,label_2,calib} and ImageSets/
  split: train          # ImageSets/train.txt (3DOP split: 3712 frames)
  val_split: val
train:
  epochs: 45
  lr_decay_epoch: 40
  batch_size: 16
  lr: 1.5e-4
  loss_weighting: uncertainty
  precision: auto       # bf16 autocast on CUDA
  num_workers: 6
  log_every: 50
  checkpoint_every: 2000
  val_every: 0
out_dir: runs/r18_paper

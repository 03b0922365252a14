"""Stereo CenterNet network (torch only, no ROS).

Public API (import from the submodules; nothing heavy is imported here):

- ``config.ModelConfig``: backbone, classes + priors by name, input size, ablation switches,
  decode thresholds; ``head_spec()`` lists the heads.
- ``network.StereoCenterNet(cfg)``: ``forward(left, right)`` on float (B, 3, H, W) RGB 0..255
  -> dict of raw head maps at stride 4; ``network.images_to_tensor(uint8 images)``.
- ``heads.activate(raw)`` -> activated maps; ``decode.decode(activated, cfg, ...)`` ->
  ``list[detections.Detections2D3D]`` (input-image pixels).
- ``checkpoint.load_model(path, device) -> (model, meta)`` (strict), ``save_checkpoint``.
- ``infer.Predictor(model, cfg, precision="auto")``: fastest numerics for the CPU/GPU
  (bf16 + channels_last with AMX/AVX512-BF16 or CUDA, exact fp32 otherwise), BatchNorm folded.
- ``targets`` (ground truth -> training targets), ``losses.StereoLoss``, ``codec`` (per-head
  encode/decode pairs), ``export`` (``sc-ros export``), ``dataset`` (torch dataset/sampler).

Backbones on CPUs: ResNet-18 + KFPN is the CPU model (trains here with bf16 autocast at
640x192, runs at 1280x384 in a few hundred ms). DLA-34 uses deformable convolutions written
in plain torch (``dcn.py``); it trains on GPUs (the paper's batch-8 config) and runs on CPUs
for offline use only (seconds per 1280x384 pair; see the network benchmark).
"""

preset: tiny-depth
image_width: 168
image_height: 126
backbone:
  hidden_size: 192
  layers: 6
  heads: 3
  mlp_ratio: 4
  patch_size: 14
  feature_layers:
  - 2
  - 4
  - 6
  pretrained: ''
head: depth
conditioning: concat
columns: 168
sdt_dim: 128
sdt_blocks: 2
decoder_dim: 128
decoder_layers: 2
decoder_heads: 4
height_bins:
- 0.25
- 0.3
- 0.35
- 0.4
- 0.45
- 0.5
- 0.55
- 0.6
- 0.65
- 0.7
- 0.75
- 0.8
- 0.85
- 0.9
h_max_range:
- 0.2
- 0.9
depth_max: 5.0

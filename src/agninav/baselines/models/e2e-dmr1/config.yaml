image_width: 168
image_height: 126
encoder: i2s
channels:
- 16
- 32
- 64
- 64
pool:
- 3
- 4
hidden: 128
i2s_model: i2s-tiny-geo-motion
trained_on: dmr1

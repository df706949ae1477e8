image_width: 168
image_height: 126
channels:
- 16
- 32
- 64
- 64
hidden: 128
trained_on: dmr1

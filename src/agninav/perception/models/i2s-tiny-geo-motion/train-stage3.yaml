data: runs/synth-32k-168
out: runs/i2s-stage3
preset: tiny-geo
config_file: ''
epochs: 3
batch_size: 32
seed: 2
curriculum: progressive
backbone_lr: 0.0001
head_lr: 0.0005
weight_decay: 0.05
heights: auto
fixed_h_max: 0.6
labels: colmin
limit_frames: 0
workers: 0
resume: false
init_from: default  # the stage-2 built-in model (commit efb0fcc)

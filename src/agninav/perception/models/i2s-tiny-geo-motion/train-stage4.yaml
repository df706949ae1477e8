data: runs/synth-32k-168-b
out: runs/i2s-stage4
preset: tiny-geo
config_file: ''
epochs: 2
batch_size: 32
seed: 4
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
init_from: default  # the stage-3 built-in model (commit e413aa8)

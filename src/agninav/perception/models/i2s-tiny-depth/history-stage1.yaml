- depth: 0.45543
  loss: 0.45543
  val_depth: 0.35536
  epoch: 0
  w_depth: 0.99708
  w_scan: 0.10292
  seconds: 482.0149
- depth: 0.32187
  loss: 0.32187
  val_depth: 0.29115
  epoch: 1
  w_depth: 0.99179
  w_scan: 0.10821
  seconds: 480.09058
- depth: 0.28982
  loss: 0.28982
  val_depth: 0.26505
  epoch: 2
  w_depth: 0.97711
  w_scan: 0.12289
  seconds: 469.00348
- depth: 0.27124
  loss: 0.27124
  val_depth: 0.25324
  epoch: 3
  w_depth: 0.93802
  w_scan: 0.16198
  seconds: 467.85204
- depth: 0.25547
  loss: 0.25547
  val_depth: 0.23435
  epoch: 4
  w_depth: 0.84404
  w_scan: 0.25596
  seconds: 472.43112
- depth: 0.24149
  loss: 0.24149
  val_depth: 0.22337
  epoch: 5
  w_depth: 0.66461
  w_scan: 0.43539
  seconds: 515.92704
- depth: 0.23156
  loss: 0.23156
  val_depth: 0.21947
  epoch: 6
  w_depth: 0.43539
  w_scan: 0.66461
  seconds: 490.31028
- depth: 0.22581
  loss: 0.22581
  val_depth: 0.22038
  epoch: 7
  w_depth: 0.25596
  w_scan: 0.84404
  seconds: 490.29851
- depth: 0.21847
  loss: 0.21847
  val_depth: 0.21104
  epoch: 8
  w_depth: 0.16198
  w_scan: 0.93802
  seconds: 489.70488
- depth: 0.21301
  loss: 0.21301
  val_depth: 0.20842
  epoch: 9
  w_depth: 0.12289
  w_scan: 0.97711
  seconds: 495.49927
- depth: 0.2116
  loss: 0.2116
  val_depth: 0.20557
  epoch: 10
  w_depth: 0.10821
  w_scan: 0.99179
  seconds: 473.83029
- depth: 0.20929
  loss: 0.20929
  val_depth: 0.20604
  epoch: 11
  w_depth: 0.10292
  w_scan: 0.99708
  seconds: 469.84252

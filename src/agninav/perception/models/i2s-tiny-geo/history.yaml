- depth: 0.16748
  loss: 0.21008
  validity: 0.0069
  regression: 0.28597
  val_validity: 0.00458
  val_regression: 0.17546
  val_mae: 0.19113
  epoch: 0
  w_depth: 0.96212
  w_scan: 0.13788
  seconds: 3099.58631
- depth: 0.15528
  loss: 0.33012
  validity: 0.00621
  regression: 0.25873
  val_validity: 0.00429
  val_regression: 0.15586
  val_mae: 0.17148
  epoch: 1
  w_depth: 0.13788
  w_scan: 0.96212
  seconds: 2917.91939

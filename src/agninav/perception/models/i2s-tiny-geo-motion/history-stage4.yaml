- depth: 0.17954
  loss: 0.20618
  validity: 0.005
  regression: 0.19255
  val_validity: 0.00445
  val_regression: 0.17597
  val_mae: 0.18909
  epoch: 0
  w_depth: 0.96212
  w_scan: 0.13788
  seconds: 2901.86874
- depth: 0.16485
  loss: 0.23289
  validity: 0.00446
  regression: 0.17382
  val_validity: 0.00413
  val_regression: 0.16076
  val_mae: 0.17242
  epoch: 1
  w_depth: 0.13788
  w_scan: 0.96212
  seconds: 1195.11353

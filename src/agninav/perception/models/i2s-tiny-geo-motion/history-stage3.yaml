- depth: 0.20262
  loss: 0.23175
  validity: 0.00585
  regression: 0.22203
  val_validity: 0.00581
  val_regression: 0.21531
  val_mae: 0.22092
  epoch: 0
  w_depth: 0.98626
  w_scan: 0.11374
  seconds: 2375.82694
- depth: 0.18478
  loss: 0.24363
  validity: 0.00537
  regression: 0.20446
  val_validity: 0.0049
  val_regression: 0.18258
  val_mae: 0.1908
  epoch: 1
  w_depth: 0.55
  w_scan: 0.55
  seconds: 3691.30064
- depth: 0.17448
  loss: 0.23304
  validity: 0.00451
  regression: 0.17109
  val_validity: 0.00467
  val_regression: 0.17377
  val_mae: 0.18523
  epoch: 2
  w_depth: 0.11374
  w_scan: 0.98626
  seconds: 1133.72425

- depth: 0.1637
  loss: 0.20188
  validity: 0.00541
  regression: 0.26782
  val_validity: 0.00338
  val_regression: 0.15728
  val_mae: 0.17251
  epoch: 0
  w_depth: 0.96212
  w_scan: 0.13788
  seconds: 1133.72779
- depth: 0.15641
  loss: 0.29679
  validity: 0.00479
  regression: 0.23816
  val_validity: 0.00329
  val_regression: 0.1516
  val_mae: 0.16616
  epoch: 1
  w_depth: 0.13788
  w_scan: 0.96212
  seconds: 837.8507

- depth: 0.16029
  loss: 0.73569
  validity: 0.00483
  regression: 0.23693
  sweep: 1.85153
  val_validity: 0.00328
  val_regression: 0.15538
  val_mae: 0.16941
  epoch: 0
  w_depth: 0.5
  w_scan: 1.0
  seconds: 551.42135
- depth: 0.15208
  loss: 0.65763
  validity: 0.00429
  regression: 0.20645
  sweep: 1.66132
  val_validity: 0.00319
  val_regression: 0.14368
  val_mae: 0.15901
  epoch: 1
  w_depth: 0.5
  w_scan: 1.0
  seconds: 524.45106

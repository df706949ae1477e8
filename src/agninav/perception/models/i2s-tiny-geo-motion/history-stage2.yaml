- depth: 0.23059
  loss: 0.2656
  validity: 0.0069
  regression: 0.26663
  val_validity: 0.00711
  val_regression: 0.27287
  val_mae: 0.26895
  epoch: 0
  w_depth: 0.98626
  w_scan: 0.11374
  seconds: 1214.38307
- depth: 0.20944
  loss: 0.2811
  validity: 0.00606
  regression: 0.24107
  val_validity: 0.00592
  val_regression: 0.21127
  val_mae: 0.2215
  epoch: 1
  w_depth: 0.55
  w_scan: 0.55
  seconds: 1342.43552
- depth: 0.1993
  loss: 0.27061
  validity: 0.00506
  regression: 0.20084
  val_validity: 0.00551
  val_regression: 0.1962
  val_mae: 0.2054
  epoch: 2
  w_depth: 0.11374
  w_scan: 0.98626
  seconds: 900.1424

- depth: 0.45558
  loss: 0.45558
  val_depth: 0.35253
  epoch: 0
  w_depth: 0.99179
  w_scan: 0.10821
  seconds: 267.31028
- depth: 0.32055
  loss: 0.32055
  val_depth: 0.29046
  epoch: 1
  w_depth: 0.84404
  w_scan: 0.25596
  seconds: 267.11299
- depth: 0.28787
  loss: 0.28787
  val_depth: 0.26533
  epoch: 2
  w_depth: 0.25596
  w_scan: 0.84404
  seconds: 269.13116
- depth: 0.27187
  loss: 0.27187
  val_depth: 0.2613
  epoch: 3
  w_depth: 0.10821
  w_scan: 0.99179
  seconds: 275.61197

- depth: 0.22549
  loss: 0.22549
  val_depth: 0.19805
  epoch: 0
  w_depth: 0.96212
  w_scan: 0.13788
  seconds: 2229.78739
- depth: 0.19951
  loss: 0.19951
  val_depth: 0.18619
  epoch: 1
  w_depth: 0.13788
  w_scan: 0.96212
  seconds: 1969.59979

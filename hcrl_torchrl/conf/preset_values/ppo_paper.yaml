# @package _global_
# paper Table 8 scale: 10M env steps, 3x256 GELU, 10 epochs, minibatch 64, clip 0.2, GAE 0.95.

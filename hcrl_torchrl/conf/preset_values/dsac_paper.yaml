# @package _global_
# DSAC-T / paper Table 8 scale: 1M env steps, 3x256 GELU, batch 256, buffer 1e6, warm-up 1e4.

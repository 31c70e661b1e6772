# @package _global_
# paper Table 8 scale: 10M env steps, 3x256 GELU, 10 epochs, minibatch 64, clip 0.2, GAE 0.95.
agent:
  compile: true   # the whole minibatch update as one compiled graph: the same updates as eager (to 1e-5 after two
                  # epochs), faster after 15-35 s of compiling per process (docs/training.md); agent.compile=false
                  # runs it eager

# a few minutes on 2 CPU cores

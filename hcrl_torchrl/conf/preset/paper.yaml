# paper-scale run (Table 8)

"""The paper's numbers, printed beside ours by experiments/study.py: Table 1 (RoboCasa;
Table 4's with-ego column is Table 1's), Table 2 (LIBERO-Plus), Table 3, Table 5 (A800),
Table 6, Table 7 (the real xArm7: Gear, Battery, Block, Laboratory), Figure 5 (10% -> 100%
of the egocentric clips). Success in %, latency in ms."""

FEW_SHOT = 0.1  # the paper's few-shot setting: 10% of the demos

PAPER = {
    "table1": {("fast", FEW_SHOT): 56.0, ("fast", 1.0): 76.3, ("joint", FEW_SHOT): 64.1, ("joint", 1.0): 78.8,
               ("lawa", FEW_SHOT): 65.6, ("lawa", 1.0): 80.8},
    "table2": {"fast": dict(camera=24.9, robot=50.7, language=76.9, light=89.2, background=62.3, noise=58.0,
                            layout=67.7, total=60.0),
               "joint": dict(camera=47.2, robot=65.3, language=91.8, light=94.8, background=57.6, noise=61.0,
                             layout=78.9, total=70.4),
               "lawa": dict(camera=69.2, robot=66.7, language=62.8, light=96.2, background=64.5, noise=85.5,
                            layout=78.6, total=74.4)},
    "table3": {"unperturbed": 80.8, "gaussian": 52.2, "shuffle": 56.4},
    "table4_noego": {("fast", FEW_SHOT): 54.5, ("fast", 1.0): 74.6, ("joint", FEW_SHOT): 63.1, ("joint", 1.0): 78.3,
                     ("lawa", FEW_SHOT): 59.7, ("lawa", 1.0): 76.3},
    "table5_ms": {"fast": 196.5, "joint": 593.1, "lawa": 338.5},
    "table6": {"none": (54.5, 74.6), "+LA": (59.7, 76.3), "+LA+EP": (64.8, 79.3), "+LA+EP+Flow": (63.5, 78.6),
               "+LA+EP+Mask": (65.6, 80.8)},
    "table7": {("fast", 0.25): 8.8, ("lawa", 0.25): 40.0, ("fast", 0.5): 20.0, ("lawa", 0.5): 56.3,
               ("fast", 1.0): 33.8, ("lawa", 1.0): 67.5},
    # Figure 5 at 10% of the clips, from its text (100% is Table 1): LAWA 77.2 full and 61.6 few-shot;
    # Fast-WAM's are Table 1's less the gains the text gives it, 1.0 (full) and 1.1 (few-shot).
    "figure5": {("lawa", 1.0): 77.2, ("lawa", FEW_SHOT): 61.6, ("fast", 1.0): 75.3, ("fast", FEW_SHOT): 54.9},
}

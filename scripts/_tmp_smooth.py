import sys; sys.path.insert(0, "/work/main/scripts"); import _bootstrap; _bootstrap.ensure()
import numpy as np
from ulpes_record.bag_reader import Bag
root = sys.argv[1]
seed = sys.argv[2] if len(sys.argv) > 2 else "seed1000"
for law in ("uptac", "tde_smc", "blf_smc", "ipd"):
    for v in ("paper", "tuned"):
        b = Bag(f"{root}/heldout/{law}/{v}/{seed}/bag")
        c = b.columns(["/ulpes/plant/interaction"])["/ulpes/plant/interaction"]
        t = c["header.stamp"]; tau = np.column_stack([c[f"motor_torque[{j}]"].astype(float) for j in (0, 1)])
        after = t >= t[0] + 0.5
        d = np.abs(np.diff(tau[after], axis=0)).mean(axis=0)
        print(f"{law:8s} {v:6s} mean|dtau_m| after T_d = {d[0]:.3g}, {d[1]:.3g}")

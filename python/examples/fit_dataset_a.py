# %% [markdown]
# # Fit rig A and look at the result
# Run from the repository root: `python python/examples/fit_dataset_a.py` (or open it in
# Jupyter/VS Code: the `# %%` markers are cells). Needs `pip install ./python matplotlib`.

# %%
import glob
import sys

import matplotlib

if "ipykernel" not in sys.modules:
    matplotlib.use("Agg")  # no display: write a PNG instead of opening a window
import matplotlib.pyplot as plt

import pneuhyd

traces = sorted(glob.glob("datasets/A/*.csv"))
fit = pneuhyd.fit(traces, free=["c_eta", "v_h0", "v_p0", "e_oil", "f_c"])
print(fit.report())

# %% The fitted parameters with their 95 % intervals
for name, p in fit.params.items():
    lo, hi = p["ci95"]
    print(f"{name:6s} {p['value']:.5g} {p['unit']:6s} [{lo:.5g}, {hi:.5g}]")

# %% Measured position against the fitted model, per trace
fig, axes = plt.subplots(len(traces), 1, figsize=(8, 2.2 * len(traces)), sharex=True)
for ax, path, tf in zip(axes, traces, fit.traces):
    measured = pneuhyd.read_trace(path)
    model = pneuhyd.replay(measured, rig=fit.rig, y0=tf["y0"])
    ax.plot(measured.time, measured.position * 1e3, ".", ms=1, label="measured")
    ax.plot(model.time, model.position * 1e3, "-", lw=1, label="model")
    ax.set_ylabel("y / mm")
    ax.set_title(path, fontsize=8)
axes[0].legend()
axes[-1].set_xlabel("t / s")
fig.tight_layout()
fig.savefig("fit_dataset_a.png", dpi=80)
print("wrote fit_dataset_a.png")

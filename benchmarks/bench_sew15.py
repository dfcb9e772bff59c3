"""bench_sew15.py OUTDIR REPS CASE... : the sewing stages' main-thread CPU, base and new side by side (issue 12, h-sew).

Captures first: `PYTHONPATH=src python benchmarks/sew15_capture.py CASE.json $CAPS/cap_NAME.pkl` (the stages' inputs of
one run); then two workers (benchmarks/sew15_worker.py), one per tree (BASE_SRC, NEW_SRC), get the same stage
calls alternating (ABBA), REPS each; medians printed, every call in OUTDIR/NAME.json.  CAPS: where the captures are.
"""
import sys, subprocess, json, os, statistics
out, reps, cases = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
os.makedirs(out, exist_ok=True)
trees = {"base": os.environ["BASE_SRC"], "new": os.environ.get("NEW_SRC", os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src"))}
caps = os.environ.get("CAPS", "/tmp/h-sew")
worker = os.path.join(os.path.dirname(os.path.abspath(__file__)), "sew15_worker.py")
stages = ["_cut", "_bridge", "_adapt", "_repair", "_checks", "_input_pairs", "mesh_facts"]
for c in cases:
    ws = {}
    for t, src in trees.items():
        ws[t] = subprocess.Popen([sys.executable, worker, f"{caps}/cap_{c}.pkl"],
                                 stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": src})
    for w in ws.values():
        assert w.stdout.readline().strip() == "ready"
    res = {t: {s: [] for s in stages} for t in trees}
    loads = []
    for r in range(reps):
        order = ("base", "new") if r % 2 == 0 else ("new", "base")
        for s in stages:
            for t in order:
                ws[t].stdin.write(s + "\n"); ws[t].stdin.flush()
                res[t][s].append(json.loads(ws[t].stdout.readline()))
        loads.append(os.getloadavg()[0])
    for w in ws.values():
        w.stdin.write("\n"); w.stdin.flush(); w.wait()
    json.dump({"res": res, "loads": loads}, open(f"{out}/{c}.json", "w"))
    b, n = res["base"], res["new"]
    print(c, "load %.1f-%.1f" % (min(loads), max(loads)), {s: (round(statistics.median(x[0] for x in b[s])), round(statistics.median(x[0] for x in n[s]))) for s in stages}, flush=True)

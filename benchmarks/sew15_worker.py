"""worker: reads 'stage' lines; runs that stage call once on a fresh copy; prints main-thread CPU ms."""
import sys, pickle, time, warnings, copy, json
warnings.simplefilter("ignore")
from facelift.surgery import pipeline
from facelift.geometry.quality import mesh_facts
cap = pickle.load(open(sys.argv[1], "rb"))
body = cap["_checks"][0][0]
calls = {st: (getattr(pipeline, st), cap[st]) for st in ("_cut", "_bridge", "_adapt", "_repair", "_checks", "_input_pairs") if st in cap}
calls["mesh_facts"] = (mesh_facts, ((body.V, body.F), {}))
for st, (f, (a, k)) in calls.items():  # warm: kernels loaded, caches filled as in a run
    aa, kk = copy.deepcopy((a, k)); f(*aa, **kk)
print("ready", flush=True)
for line in sys.stdin:
    st = line.strip()
    if not st:
        break
    f, (a, k) = calls[st]
    aa, kk = copy.deepcopy((a, k))
    t0 = time.thread_time(); w0 = time.perf_counter()
    f(*aa, **kk)
    print(json.dumps([(time.thread_time() - t0) * 1000, (time.perf_counter() - w0) * 1000]), flush=True)

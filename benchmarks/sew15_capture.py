"""python capture.py CASE OUT.pkl : pickles the args of the sewing stages of one run."""
import sys, pickle, warnings, functools
warnings.simplefilter("ignore")
import facelift
from facelift.surgery import pipeline
cap = {}
def wrap(name):
    orig = getattr(pipeline, name)
    @functools.wraps(orig)
    def f(*a, **k):
        out = orig(*a, **k)
        if name not in cap:
            cap[name] = (a, k)
        return out
    setattr(pipeline, name, f)
for n in ("_cut", "_bridge", "_adapt", "_fill", "_repair", "_compact", "_checks", "_splice", "_input_pairs"):
    wrap(n)
r = pipeline.run(facelift.load_case(sys.argv[1]))
# background results for checks are in the kwargs already (body_facts, body_pairs)
pickle.dump(cap, open(sys.argv[2], "wb"))
print({k: len(v[0]) for k, v in cap.items()}, r.report["checks"]["valid"])

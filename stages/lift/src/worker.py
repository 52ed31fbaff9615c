# hoiprior provider worker (embedded in the `lift` stage; started as `python3 -c <this> SPEC`).
# Imports `module:function` once, then answers one JSON request per stdin line: arrays are
# .npy files named in the request, plain values are passed as they are; the callable returns an
# array (depth, mask) or a dict of arrays (mesh), written back as .npy files. Anything the
# provider prints goes to stderr, so stdout carries only the protocol.
import importlib
import json
import sys
import traceback

proto = sys.stdout
sys.stdout = sys.stderr


def reply(obj):
    proto.write(json.dumps(obj) + "\n")
    proto.flush()


try:
    import numpy as np

    module, _, name = sys.argv[1].partition(":")
    fn = getattr(importlib.import_module(module), name)
except Exception:
    reply({"ok": False, "error": traceback.format_exc()})
    sys.exit(0)
reply({"ok": True, "ready": sys.argv[1]})

for line in sys.stdin:
    try:
        req = json.loads(line)
        kwargs = {k: np.load(v) for k, v in req["arrays"].items()}
        kwargs.update(req.get("values", {}))
        out = fn(**kwargs)
        if not isinstance(out, dict):
            out = {"result": out}
        paths = {}
        for k, v in out.items():
            p = "%s_%s.npy" % (req["out"], k)
            a = np.asarray(v)
            if a.dtype == np.bool_:
                a = a.astype(np.uint8)
            np.save(p, np.ascontiguousarray(a))
            paths[k] = p
        reply({"ok": True, "arrays": paths})
    except Exception:
        reply({"ok": False, "error": traceback.format_exc()})

"""Independent numpy reference for cassette's policy loaders (no torch).

usage: policy_ref.py torch ASSETS_DIR REFERENCE_DIR   -> JSON: inputs and outputs for the apex and roadrunner files
       policy_ref.py checkpoint FILE.safetensors       -> JSON: inputs and outputs of a cassette-actor-v1 checkpoint
apex files are read with REFERENCE_DIR/apex_loop.py's load_apex; the roadrunner zip files and safetensors
files are parsed here. All maths is float64 on the float32 weights; inputs are float32 values."""
import collections, json, math, os, pickle, struct, sys, zipfile
import numpy as np


def rng_inputs(seed, n, dim, mean=None, scale=None):
    r = np.random.default_rng(seed)
    x = r.standard_normal((n, dim))
    if mean is not None:
        x = mean + scale * 0.5 * x
    return x.astype(np.float32)


# ---- roadrunner: zip state dict -> numpy ----
class _Storage:
    def __init__(self, zf, prefix, key, dtype):
        self.array = np.frombuffer(zf.read(f'{prefix}data/{key}'), dtype=dtype).astype(np.float64)


def _rebuild_tensor(storage, offset, size, stride, *rest):
    a = storage.array
    if not size:
        return a[offset:offset + 1].reshape(())
    idx = offset + sum(np.arange(n).reshape([-1 if i == k else 1 for i in range(len(size))]) * s
                       for k, (n, s) in enumerate(zip(size, stride)))
    return a[idx]


class _ZipUnpickler(pickle.Unpickler):
    def __init__(self, f, zf, prefix):
        super().__init__(f); self.zf, self.prefix = zf, prefix

    def find_class(self, module, name):
        if module == 'torch._utils' and name == '_rebuild_tensor_v2': return _rebuild_tensor
        if module == 'torch._utils' and name == '_rebuild_parameter': return lambda t, *a: t
        if module == 'collections' and name == 'OrderedDict': return collections.OrderedDict
        if module == 'torch' and name == 'FloatStorage': return '<f4'
        raise pickle.UnpicklingError(f'unexpected global {module}.{name}')

    def persistent_load(self, pid):
        assert pid[0] == 'storage'
        return _Storage(self.zf, self.prefix, pid[2], pid[1])


def load_roadrunner(path):
    zf = zipfile.ZipFile(path)
    pkl = [n for n in zf.namelist() if n.endswith('data.pkl')][0]
    prefix = pkl[:-len('data.pkl')]
    import io
    top = _ZipUnpickler(io.BytesIO(zf.read(pkl)), zf, prefix).load()
    return top, top['model_state_dict']


def lstm_run(top, sd, xs):
    layers = 0
    while f'lstm.weight_ih_l{layers}' in sd: layers += 1
    H = sd['lstm.weight_hh_l0'].shape[1]
    h = [np.zeros(H) for _ in range(layers)]; c = [np.zeros(H) for _ in range(layers)]
    mean = np.asarray(top['welford_state_mean'], float); std = np.sqrt(np.asarray(top['welford_state_mean_diff'], float) / top['welford_state_n'])
    sig = lambda v: 1 / (1 + np.exp(-v))
    outs = []
    for x in xs:
        inp = (x.astype(np.float64) - mean) / std
        for k in range(layers):
            g = sd[f'lstm.weight_ih_l{k}'] @ inp + sd[f'lstm.bias_ih_l{k}'] + sd[f'lstm.weight_hh_l{k}'] @ h[k] + sd[f'lstm.bias_hh_l{k}']
            i, f, gg, o = sig(g[:H]), sig(g[H:2 * H]), np.tanh(g[2 * H:3 * H]), sig(g[3 * H:])
            c[k] = f * c[k] + i * gg; h[k] = o * np.tanh(c[k]); inp = h[k]
        outs.append(sd['means.weight'] @ inp + sd['means.bias'])
    return outs


def apex_run(W, xs):
    layers = 0
    while f'actor_layers.{layers}.weight' in W: layers += 1
    outs = []
    for x in xs:
        v = (x.astype(np.float64) - W['obs_mean']) / W['obs_std']
        for l in range(layers): v = np.maximum(0, W[f'actor_layers.{l}.weight'] @ v + W[f'actor_layers.{l}.bias'])
        outs.append(W['means.weight'] @ v + W['means.bias'])
    return outs


def torch_cases(assets, refdir):
    sys.path.insert(0, refdir)
    from apex_loop import load_apex
    cases = []
    apex_dir = os.path.join(assets, 'policies/apex')
    for i, name in enumerate(sorted(n for n in os.listdir(apex_dir) if n.endswith('.pt'))):
        W = load_apex(os.path.join(apex_dir, name))
        xs = rng_inputs(10 + i, 6, W['obs_mean'].shape[0], W['obs_mean'], W['obs_std'])
        cases.append({'file': f'policies/apex/{name}', 'kind': 'apex', 'obs_mean_len': int(W['obs_mean'].shape[0]),
                      'inputs': xs.tolist(), 'outputs': [o.tolist() for o in apex_run(W, xs)]})
    rr_dir = os.path.join(assets, 'policies/roadrunner')
    for i, name in enumerate(sorted(n for n in os.listdir(rr_dir) if n.endswith('.pt'))):
        top, sd = load_roadrunner(os.path.join(rr_dir, name))
        dim = sd['lstm.weight_ih_l0'].shape[1]
        xs = rng_inputs(20 + i, 8, dim) * 0.7
        xs[4] = xs[3]  # the same observation twice: only the recurrent state can tell the outputs apart
        cases.append({'file': f'policies/roadrunner/{name}', 'kind': 'roadrunner', 'obs_dim': int(dim),
                      'inputs': xs.tolist(), 'outputs': [o.tolist() for o in lstm_run(top, sd, xs)]})
    return cases


def load_safetensors(path):
    raw = open(path, 'rb').read()
    n = struct.unpack('<Q', raw[:8])[0]
    header = json.loads(raw[8:8 + n]); body = raw[8 + n:]
    meta = header.pop('__metadata__', {})
    T = {}
    for k, v in header.items():
        assert v['dtype'] == 'F32', v
        a, b = v['data_offsets']
        T[k] = np.frombuffer(body[a:b], dtype='<f4').astype(np.float64).reshape(v['shape'])
    return T, meta


def checkpoint_case(path):
    T, meta = load_safetensors(path)
    assert meta['format'] == 'cassette-actor-v1', meta
    layers = 0
    while f'actor.{layers}.weight' in T: layers += 1
    xs = rng_inputs(30, 6, T['obs_mean'].shape[0], T['obs_mean'], T['obs_std'])
    outs = []
    for x in xs:
        v = (x.astype(np.float64) - T['obs_mean']) / T['obs_std']
        for l in range(layers):
            v = T[f'actor.{l}.weight'] @ v + T[f'actor.{l}.bias']
            if l + 1 < layers: v = np.maximum(0, v)
        lo, hi = T['action_low'], T['action_high']
        outs.append(lo + (np.tanh(v) + 1) / 2 * (hi - lo))
    return {'meta': meta, 'inputs': xs.tolist(), 'outputs': [o.tolist() for o in outs]}


if __name__ == '__main__':
    if sys.argv[1] == 'torch':
        print(json.dumps(torch_cases(sys.argv[2], sys.argv[3])))
    elif sys.argv[1] == 'checkpoint':
        print(json.dumps(checkpoint_case(sys.argv[2])))
    else:
        sys.exit(f'unknown mode {sys.argv[1]}')

// ONNX Runtime peer (npm onnxruntime-node, CPU execution provider): runs a
// RAFT model exported by export_onnx.py, intra-op threads as given, one
// inter-op thread, full graph optimisation. One warm-up then REPS timed frame
// pairs; median as one JSON line. Inputs match torch_time.py's: uniform
// [-1, 1) image and the same image rolled by (2, 3) px.
//
//   node bench/peers/ort_time.js MODEL.onnx HEIGHT WIDTH THREADS REPS [PAIR.u8]
// PAIR.u8: raw uint8 (2, HEIGHT, WIDTH, 3) frames, normalised 2 * (x / 255) - 1
// like the other engines; without it, pseudo-random frames are made here.
'use strict';
const fs = require('fs');
const path = require('path');
const ort = require(path.join(__dirname, 'node_modules', 'onnxruntime-node'));

function median(xs) {
  const s = [...xs].sort((a, b) => a - b);
  const n = s.length;
  return n % 2 ? s[(n - 1) / 2] : 0.5 * (s[n / 2 - 1] + s[n / 2]);
}

async function main() {
  const [modelPath, hs, ws, ts, rs, pairPath] = process.argv.slice(2);
  if (!rs) {
    console.error('usage: node ort_time.js MODEL.onnx HEIGHT WIDTH THREADS REPS');
    process.exit(2);
  }
  const H = +hs, W = +ws, threads = +ts, reps = +rs;
  const session = await ort.InferenceSession.create(modelPath, {
    executionProviders: ['cpu'],
    intraOpNumThreads: threads,
    interOpNumThreads: 1,
    graphOptimizationLevel: 'all',
  });
  const a = new Float32Array(3 * H * W);  // (1, 3, H, W)
  const b = new Float32Array(3 * H * W);  // (1, 3, H, W)
  if (pairPath) {
    const u8 = fs.readFileSync(pairPath);  // (2, H, W, 3)
    if (u8.length !== 2 * H * W * 3) throw new Error(pairPath + ' is not a (2, ' + H + ', ' + W + ', 3) uint8 file');
    for (const [k, dst] of [[0, a], [1, b]])
      for (let y = 0; y < H; ++y)
        for (let x = 0; x < W; ++x)
          for (let c = 0; c < 3; ++c)
            dst[(c * H + y) * W + x] = (u8[((k * H + y) * W + x) * 3 + c] / 255) * 2 - 1;
  } else {
    // Deterministic LCG so every run sees the same inputs; b is a rolled by (2, 3).
    let seed = 12345;
    const rnd = () => ((seed = (seed * 1103515245 + 12345) >>> 0) / 4294967296) * 2 - 1;
    for (let i = 0; i < a.length; ++i) a[i] = rnd();
    for (let c = 0; c < 3; ++c)
      for (let y = 0; y < H; ++y)
        for (let x = 0; x < W; ++x)
          b[(c * H + y) * W + x] = a[(c * H + (y - 2 + H) % H) * W + (x - 3 + W) % W];
  }
  const feeds = {
    image1: new ort.Tensor('float32', a, [1, 3, H, W]),
    image2: new ort.Tensor('float32', b, [1, 3, H, W]),
  };
  let out = await session.run(feeds);  // warm-up
  const times = [];
  for (let r = 0; r < reps; ++r) {
    const t0 = process.hrtime.bigint();
    out = await session.run(feeds);
    times.push(Number(process.hrtime.bigint() - t0) / 1e9);
  }
  const flow = out.flow;  // (1, 2, H, W)
  let meanAbs = 0;
  for (let i = 0; i < flow.data.length; ++i) meanAbs += Math.abs(flow.data[i]);
  meanAbs /= flow.data.length;
  let version = '?';
  try {
    version = require(path.join(__dirname, 'node_modules', 'onnxruntime-node', 'package.json')).version;
  } catch (e) { /* version is informative only */ }
  console.log(JSON.stringify({
    engine: 'onnxruntime', median_s: median(times), runs_s: times, ort: version, threads,
    flow_shape: flow.dims, flow_u00: flow.data[0], flow_mean_abs: meanAbs,
  }));
}

main().catch((e) => {
  console.error('error: ' + (e && e.message ? e.message : e));
  process.exit(1);
});

// Runs an ONNX file in ONNX Runtime (onnxruntime-web, its WebAssembly build under Node) for the
// deploy tests: node onnx_run.mjs ORT_MODULE JOB.json, where JOB.json is
//   {"model": PATH, "type": "float64"|"float32",
//    "inputs": {NAME: {"file": PATH, "dims": [..]}}, "outputs": {NAME: PATH}}
// and every file holds little-endian raw values of the type. Prints the session's input and
// output names as JSON; exits 1 on any error.
import { readFileSync, writeFileSync } from 'node:fs';
import { pathToFileURL } from 'node:url';

const [ortModule, jobPath] = process.argv.slice(2);
const ort = await import(pathToFileURL(ortModule).href);
ort.env.wasm.numThreads = 1;
const job = JSON.parse(readFileSync(jobPath, 'utf8'));
const Typed = job.type === 'float64' ? Float64Array : Float32Array;
const session = await ort.InferenceSession.create(readFileSync(job.model));
const feeds = {};
for (const [name, { file, dims }] of Object.entries(job.inputs)) {
  const buf = readFileSync(file);
  const data = new Typed(buf.buffer.slice(buf.byteOffset, buf.byteOffset + buf.byteLength));
  feeds[name] = new ort.Tensor(job.type, data, dims);
}
const out = await session.run(feeds);
for (const [name, file] of Object.entries(job.outputs)) {
  if (!out[name]) throw new Error(`no output ${name}`);
  if (out[name].type !== job.type) throw new Error(`${name} is ${out[name].type}`);
  const d = out[name].data;
  writeFileSync(file, Buffer.from(d.buffer, d.byteOffset, d.byteLength));
}
console.log(JSON.stringify({ inputs: session.inputNames, outputs: session.outputNames,
                             dims: Object.fromEntries(Object.entries(out).map(([k, v]) => [k, v.dims])) }));

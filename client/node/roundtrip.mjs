// A motion.v1 client in Node.js, loading the repository's .proto files at
// run time (no generated code): uploads a demonstration, fits it while
// reading the progress stream, plays it on the simulated robot `sim`,
// watches a few samples, modulates, stops, and shows how an error looks.
// Rerunnable: it first removes what an earlier run stored under its name.
//
//   cd client/node && npm install
//   node roundtrip.mjs --server 127.0.0.1:50051 [--token T] [--ca-cert ca.pem]
//
// Exit status 0 on success; prints one JSON line with what it saw.
import { readFileSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";
import { parseArgs } from "node:util";
import grpc from "@grpc/grpc-js";
import protoLoader from "@grpc/proto-loader";

const { values: opts } = parseArgs({
  options: {
    server: { type: "string", default: process.env.MOTION_SERVER?.replace(/^https?:\/\//, "") || "127.0.0.1:50051" },
    token: { type: "string", default: process.env.MOTION_TOKEN },
    "ca-cert": { type: "string", default: process.env.MOTION_CA_CERT },
    name: { type: "string", default: "node-demo" },
  },
});

const protoDir = join(dirname(fileURLToPath(import.meta.url)), "..", "..", "proto");
const definition = protoLoader.loadSync(
  ["demonstration", "pattern", "robot", "session"].map((f) => `motion/v1/${f}.proto`),
  {
    includeDirs: [protoDir],
    keepCase: true, // field names as in the .proto (snake_case)
    longs: String, // the 64-bit fields (unix_ms, tick, samples) as strings, not lossy numbers
    enums: String, // enum values by name: "SESSION_STATE_RUNNING"
    defaults: true, // zero values present (proto3 omits them on the wire)
    oneofs: true, // a oneof's case in a field named after it: msg.event === "progress"
  },
);
const v1 = grpc.loadPackageDefinition(definition).motion.v1;

const credentials = opts["ca-cert"]
  ? grpc.credentials.createSsl(readFileSync(opts["ca-cert"]))
  : grpc.credentials.createInsecure();
const metadata = () => {
  const md = new grpc.Metadata();
  if (opts.token) md.set("authorization", `Bearer ${opts.token}`);
  return md;
};
const client = (Service) => new Service(opts.server, credentials);
const demos = client(v1.DemonstrationService);
const patterns = client(v1.PatternService);
const sessions = client(v1.SessionService);

// A unary call as a promise.
const call = (stub, method, request) =>
  new Promise((resolve, reject) =>
    stub[method](request, metadata(), (err, answer) => (err ? reject(err) : resolve(answer))),
  );
// Ignores NOT_FOUND (nothing to remove).
const unlessMissing = (p) => p.catch((e) => { if (e.code !== grpc.status.NOT_FOUND) throw e; });

async function upload(name) {
  return new Promise((resolve, reject) => {
    const stream = demos.UploadDemonstration(metadata(), (err, answer) => (err ? reject(err) : resolve(answer)));
    stream.write({ header: { name, dof_names: ["l_knee", "r_knee"], tags: ["node"], source: "roundtrip.mjs" } });
    const n = 6000;
    const dt = 0.001;
    for (let start = 0; start < n; start += 1000) {
      const times = [];
      const values = []; // row-major: one value per DOF per sample
      for (let i = start; i < Math.min(start + 1000, n); i++) {
        const t = i * dt;
        times.push(t);
        values.push(0.6 + 0.4 * Math.sin(2 * Math.PI * t), 0.6 - 0.4 * Math.sin(2 * Math.PI * t));
      }
      stream.write({ chunk: { times, values } });
    }
    stream.write({ complete: { total_samples: n } });
    stream.end();
  });
}

function fit(name) {
  return new Promise((resolve, reject) => {
    const stages = [];
    let pattern = null;
    const stream = patterns.FitPattern(
      { demonstration: name, library: name, parameters: { method: "FIT_METHOD_BATCH" } },
      metadata(),
    );
    stream.on("data", (m) => {
      if (m.event === "progress") stages.push(m.progress.stage);
      else if (m.event === "pattern") pattern = m.pattern;
    });
    stream.on("error", reject);
    stream.on("end", () => resolve({ stages, pattern }));
  });
}

function watch(id, samples) {
  return new Promise((resolve, reject) => {
    const seen = [];
    const stream = sessions.WatchSession({ id, rate_hz: 20 }, metadata());
    stream.on("data", (m) => {
      seen.push({ t: m.t, tick: m.tick, state: m.state, setpoint: m.setpoint, measured: m.measured });
      if (seen.length >= samples) stream.cancel();
    });
    stream.on("error", (e) => (e.code === grpc.status.CANCELLED ? resolve(seen) : reject(e)));
    stream.on("end", () => resolve(seen));
  });
}

async function main() {
  const name = opts.name;
  await unlessMissing(call(patterns, "DeletePattern", { pattern: { library: name }, all_versions: true }));
  await unlessMissing(call(demos, "DeleteDemonstration", { name }));
  const stored = (await upload(name)).demonstration;
  const { stages, pattern } = await fit(name);
  const started = (await call(sessions, "StartSession", {
    robot: "sim",
    pattern: { library: name },
    tick_hz: 1000,
    soft_start_s: 0.5,
  })).session;
  const samples = await watch(started.id, 10);
  const modulated = (await call(sessions, "ModulateSession", {
    id: started.id,
    modulation: { frequency_hz: 1.5, ramp_s: 0.3 },
  })).parameters;
  // An error: a status code and a message, as from any gRPC client.
  const refused = await call(sessions, "ModulateSession", {
    id: started.id,
    modulation: { amplitude_scale: 5, ramp_s: 0.3 },
  }).catch((e) => ({ code: grpc.status[e.code], details: e.details }));
  const stopped = (await call(sessions, "StopSession", { id: started.id, mode: "STOP_MODE_HOLD" })).session;
  const result = {
    samples: stored.samples, // a 64-bit field: a string with longs: String
    version: pattern.version,
    frequency_hz: pattern.frequency_hz,
    stages,
    session: started.id,
    watched: samples.length,
    last_tick: samples.at(-1)?.tick,
    modulated_hz: modulated.frequency_hz,
    refused,
    stop_answer: stopped.state,
  };
  console.log(JSON.stringify(result));
  const ok = Math.abs(pattern.frequency_hz - 1) < 0.01 && samples.length >= 5 && refused.code === "FAILED_PRECONDITION";
  process.exit(ok ? 0 : 1);
}

main().catch((e) => {
  console.error(`error: ${grpc.status[e.code] ?? ""} ${e.details ?? e.message}`);
  process.exit(1);
});

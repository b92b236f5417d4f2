'use strict';
// A Node.js client for hazmapd: the services of proto/hazmap/v1 loaded at run
// time (no generated code), promise-returning calls, resumable uploads and
// job watching. Errors are HazmapError with the gRPC code's name.
const crypto = require('crypto');
const fs = require('fs');
const path = require('path');
const grpc = require('@grpc/grpc-js');
const protoLoader = require('@grpc/proto-loader');

const PROTO_DIR = path.join(__dirname, '..', '..', 'proto');
const CHUNK_BYTES = 1 << 20;

class HazmapError extends Error {
  constructor(code, message) {
    super(`${code}: ${message}`);
    this.code = code;  // 'NOT_FOUND', 'INVALID_ARGUMENT', ...
    this.details = message;
  }
}

function codeName(code) {
  return Object.keys(grpc.status).find((k) => grpc.status[k] === code) || String(code);
}

function wrapError(e) {
  return e && typeof e.code === 'number' ? new HazmapError(codeName(e.code), e.details) : e;
}

function loadServices() {
  const files =
      ['common', 'session', 'job', 'map', 'planning', 'hazard'].map((f) => `hazmap/v1/${f}.proto`);
  files.push('grpc/health/v1/health.proto');
  const def = protoLoader.loadSync(files, {
    includeDirs: [PROTO_DIR],
    keepCase: true,  // field names as in the .proto files: session_id, xyz_m
    longs: Number,   // counts stay below 2^53
    enums: String,
    defaults: true,
    oneofs: true,
  });
  return grpc.loadPackageDefinition(def);
}

// An axis-aligned world box from its corners [x, y, z], metres.
function boxRegion(min, max) {
  const v = (a) => ({x: a[0], y: a[1], z: a[2]});
  return {aabb: {min_m: v(min), max_m: v(max)}};
}

function sha256File(file) {
  const hash = crypto.createHash('sha256');
  const fd = fs.openSync(file, 'r');
  try {
    const buf = Buffer.alloc(CHUNK_BYTES);
    for (let n; (n = fs.readSync(fd, buf, 0, buf.length, null)) > 0;)
      hash.update(buf.subarray(0, n));
  } finally {
    fs.closeSync(fd);
  }
  return hash.digest('hex');
}

// Top-level directories beside a session, never uploaded: the simulator's
// truth and the ship's documents (ingest/session.h, IsBesideSession).
const BESIDE_SESSION = new Set(['truth', 'ihm']);

// Files of a session directory, as the upload manifest wants them.
function manifest(dir) {
  const out = [];
  const walk = (d) => {
    const entries = fs.readdirSync(d, {withFileTypes: true});
    entries.sort((a, b) => (a.name < b.name ? -1 : 1));
    for (const e of entries) {
      const p = path.join(d, e.name);
      if (e.isDirectory()) {
        if (d === dir && BESIDE_SESSION.has(e.name)) continue;
        walk(p);
      } else if (e.isFile()) {
        out.push({
          path: path.relative(dir, p).split(path.sep).join('/'),
          size_bytes: fs.statSync(p).size,
          sha256: sha256File(p),
          abs: p,
        });
      }
    }
  };
  walk(dir);
  return out;
}

class Hazmap {
  // address: 'host:port'. options.token: the bearer token; options.tlsCaPem:
  // the CA certificate (PEM) when hazmapd serves TLS; options.tlsServerName:
  // the name its certificate carries, when the address is an IP.
  constructor(address, options = {}) {
    const pkg = loadServices();
    const v1 = pkg.hazmap.v1;
    const creds = options.tlsCaPem ? grpc.credentials.createSsl(Buffer.from(options.tlsCaPem)) :
                                     grpc.credentials.createInsecure();
    const grpcOptions = {'grpc.max_receive_message_length': 64 << 20};
    if (options.tlsServerName) grpcOptions['grpc.ssl_target_name_override'] = options.tlsServerName;
    this.sessions = new v1.SessionService(address, creds, grpcOptions);
    this.jobs = new v1.JobService(address, creds, grpcOptions);
    this.map = new v1.MapService(address, creds, grpcOptions);
    this.planning = new v1.PlanningService(address, creds, grpcOptions);
    this.hazards = new v1.HazardService(address, creds, grpcOptions);
    this.healthClient = new pkg.grpc.health.v1.Health(address, creds, grpcOptions);
    this.token = options.token || '';
    this.timeoutS = options.timeoutS || 60;
  }

  close() {
    for (const c
             of [this.sessions, this.jobs, this.map, this.planning, this.hazards,
                 this.healthClient])
      c.close();
  }

  metadata() {
    const md = new grpc.Metadata();
    if (this.token) md.set('authorization', `Bearer ${this.token}`);
    return md;
  }

  deadline(timeoutS) {
    return new Date(Date.now() + 1000 * (timeoutS || this.timeoutS));
  }

  // Any unary call: call('map', 'ClassSummary', {session_id}).
  call(service, method, request, timeoutS) {
    return new Promise((resolve, reject) => {
      this[service][method](
          request, this.metadata(), {deadline: this.deadline(timeoutS)},
          (err, reply) => (err ? reject(wrapError(err)) : resolve(reply)));
    });
  }

  // Any server-streaming call; onMessage gets each message. Resolves when the
  // stream ends.
  stream(service, method, request, onMessage, timeoutS) {
    return new Promise((resolve, reject) => {
      const s =
          this[service][method](request, this.metadata(), {deadline: this.deadline(timeoutS)});
      s.on('data', onMessage);
      s.on('error', (e) => reject(wrapError(e)));
      s.on('end', resolve);
    });
  }

  async health() {
    const reply = await new Promise((resolve, reject) => {
      this.healthClient.Check(
          {}, new grpc.Metadata(), {deadline: this.deadline(5)},
          (err, r) => (err ? reject(wrapError(err)) : resolve(r)));
    });
    return reply.status === 'SERVING';
  }

  async listSessions(ship = '') {
    return (await this.call('sessions', 'ListSessions', {ship})).sessions;
  }

  getSession(sessionId) {
    return this.call('sessions', 'GetSession', {session_id: sessionId});
  }

  // Uploads a session directory and commits it; sends only the bytes the
  // server lacks, so a second call after a dropped connection resumes.
  // onProgress(sentBytes, totalBytes, path). Resolves {session_id, job_id}.
  async upload(dir, onProgress = () => {}) {
    const files = manifest(dir);
    const started = await this.call(
        'sessions', 'StartUpload',
        {files: files.map(({path: p, size_bytes, sha256}) => ({path: p, size_bytes, sha256}))});
    const uploadId = started.upload_id;
    const held = new Map(started.status.files.map((f) => [f.path, f.received_bytes]));
    const total = files.reduce((n, f) => n + f.size_bytes, 0);
    const sent = started.status.received_bytes;
    if (sent < total) await this.sendFiles(uploadId, files, held, sent, total, onProgress);
    return this.call('sessions', 'CommitUpload', {upload_id: uploadId});
  }

  // Streams what the server lacks of each file, from where its copy ends.
  async sendFiles(uploadId, files, held, sent, total, onProgress) {
    let call;
    const finished = new Promise((resolve, reject) => {
      call = this.sessions.UploadFiles(
          this.metadata(), {deadline: this.deadline(24 * 3600)},
          (err, status) => (err ? reject(wrapError(err)) : resolve(status)));
    });
    // Waits while gRPC's buffer is full, so memory stays at a few chunks
    // however large the session; a refusal by the server ends the wait.
    const send = (chunk) => call.write(chunk) ?
        Promise.resolve() :
        Promise.race([new Promise((r) => call.once('drain', r)), finished]);
    let first = true;
    for (const f of files) {
      const fd = fs.openSync(f.abs, 'r');
      try {
        for (let off = held.get(f.path) || 0; off < f.size_bytes; off += CHUNK_BYTES) {
          const data = Buffer.alloc(Math.min(CHUNK_BYTES, f.size_bytes - off));
          fs.readSync(fd, data, 0, data.length, off);
          await send({upload_id: first ? uploadId : '', path: f.path, offset: off, data});
          first = false;
          sent += data.length;
          onProgress(sent, total, f.path);
        }
      } finally {
        fs.closeSync(fd);
      }
    }
    call.end();
    await finished;
  }

  // Follows a job until it ends; onUpdate(job) on every change. Resolves the
  // last state; rejects with FAILED_PRECONDITION when the job failed.
  async watchJob(jobId, onUpdate = () => {}) {
    let last = null;
    await this.stream('jobs', 'WatchJob', {job_id: jobId}, (job) => {
      last = job;
      onUpdate(job);
    }, 24 * 3600);
    if (last && last.state === 'failed')
      throw new HazmapError('FAILED_PRECONDITION', `job ${jobId} failed: ${last.error}`);
    return last;
  }

  // The map's points in a world box: {xyz_m: Float32Array (x0 y0 z0 ...),
  // count, total, truncated, attributes}.
  async pointsInRegion(sessionId, min, max, maxPoints = 0) {
    const parts = [];
    let total = 0, truncated = false, attributes = [];
    await this.stream(
        'map', 'PointsInRegion',
        {session_id: sessionId, region: boxRegion(min, max), max_points: maxPoints}, (chunk) => {
          if (chunk.attributes.length) attributes = chunk.attributes;
          if (chunk.total_points) total = chunk.total_points;
          truncated = truncated || chunk.truncated;
          parts.push(Float32Array.from(chunk.xyz_m));
        });
    const xyz = new Float32Array(parts.reduce((n, p) => n + p.length, 0));
    let at = 0;
    for (const p of parts) xyz.set(p, at), at += p.length;
    return {xyz_m: xyz, count: xyz.length / 3, total, truncated, attributes};
  }

  classSummary(sessionId, instances = false) {
    return this.call('map', 'ClassSummary', {session_id: sessionId, instances});
  }

  labelsInRegion(sessionId, min, max, classes = []) {
    return this.call(
        'map', 'LabelsInRegion', {session_id: sessionId, region: boxRegion(min, max), classes});
  }

  gasHotspots(sessionId, species = '') {
    return this.call('map', 'GasHotspots', {session_id: sessionId, species});
  }

  queryHazards(request) {
    return this.call('hazards', 'QueryHazards', request);
  }
}

module.exports = {
  Hazmap,
  HazmapError,
  boxRegion
};

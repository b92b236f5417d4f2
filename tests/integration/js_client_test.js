'use strict';
// Drives hazmapd from Node.js (@grpc/grpc-js from npm, through clients/js):
// health, token refusal, a resumed upload, job watching, a region query that
// must return every map point, error codes, hazmap-report.js --json, and TLS.
//
//   node js_client_test.js --hazmapd PATH --hazmap PATH --client-dir clients/js
const assert = require('assert');
const childProcess = require('child_process');
const crypto = require('crypto');
const fs = require('fs');
const os = require('os');
const path = require('path');

const args = {};
for (let i = 2; i + 1 < process.argv.length; i += 2)
  args[process.argv[i].slice(2)] = process.argv[i + 1];
for (const k of ['hazmapd', 'hazmap', 'client-dir']) {
  if (!args[k]) throw new Error(`--${k} is required`);
}
const clientDir = path.resolve(args['client-dir']);
if (!fs.existsSync(path.join(clientDir, 'node_modules', '@grpc', 'grpc-js'))) {
  console.error(
      `${clientDir}/node_modules lacks @grpc/grpc-js: run deploy/setup.sh ` +
      `(npm ci --prefix ${clientDir})`);
  process.exit(1);
}
const {Hazmap, HazmapError} = require(path.join(clientDir, 'hazmap.js'));

let failures = 0;
async function check(what, body) {
  try {
    await body();
    console.log(`ok   ${what}`);
  } catch (e) {
    ++failures;
    console.log(`FAIL ${what}: ${e.stack || e}`);
  }
}

async function expectCode(code, promise) {
  try {
    await promise;
  } catch (e) {
    assert.ok(e instanceof HazmapError, `not a HazmapError: ${e}`);
    assert.strictEqual(e.code, code, e.message);
    return e;
  }
  assert.fail(`expected ${code}, the call succeeded`);
}

// hazmapd on a free loopback port, with its own data directory and log.
async function startServer(tmp, name, extraArgs) {
  const portFile = path.join(tmp, `${name}.port`);
  const proc = childProcess.spawn(
      args.hazmapd,
      [
        '--data-dir',
        path.join(tmp, `${name}-data`),
        '--listen',
        '127.0.0.1:0',
        '--port-file',
        portFile,
        '--log-format',
        'json',
        ...extraArgs,
      ],
      {stdio: ['ignore', 'ignore', fs.openSync(path.join(tmp, `${name}.log`), 'w')]});
  for (let i = 0; i < 500 && !fs.existsSync(portFile); ++i)
    await new Promise((r) => setTimeout(r, 20));
  if (!fs.existsSync(portFile))
    throw new Error(
        `hazmapd (${name}) did not start: ${fs.readFileSync(path.join(tmp, `${name}.log`))}`);
  return {proc, address: `127.0.0.1:${fs.readFileSync(portFile, 'utf8').trim()}`};
}

async function main() {
  const tmp = fs.mkdtempSync(path.join(os.tmpdir(), 'hazmap-js-'));
  const session = path.join(tmp, 's');
  childProcess.execFileSync(args.hazmap, ['sample', '--out', session, '--frames', '3']);
  const token = 'js-secret';
  fs.writeFileSync(
      path.join(tmp, 'tokens'),
      `uploader ${crypto.createHash('sha256').update(token).digest('hex')} node\n`);
  const server = await startServer(tmp, 'plain', ['--tokens-file', path.join(tmp, 'tokens')]);
  let tlsServer;
  try {
    const address = server.address;
    const client = new Hazmap(address, {token});
    const anonymous = new Hazmap(address);

    await check('health SERVING', async () => assert.strictEqual(await client.health(), true));
    await check(
        'no token -> UNAUTHENTICATED',
        () => expectCode('UNAUTHENTICATED', anonymous.listSessions()));
    await check('a path out of the session -> INVALID_ARGUMENT', async () => {
      const e = await expectCode('INVALID_ARGUMENT', client.call('sessions', 'StartUpload', {
        files: [{path: '../../etc/passwd', size_bytes: 3, sha256: 'ab'.repeat(32)}],
      }));
      assert.match(e.details, /escapes/);
    });

    // Half of the first file goes up by hand, as from a dropped connection;
    // upload() must send only the rest.
    let committed;
    await check('an interrupted upload resumes and commits', async () => {
      const all = [];
      const walk = (d) => {
        for (const e of fs.readdirSync(d, {withFileTypes: true})) {
          const p = path.join(d, e.name);
          if (e.isDirectory())
            walk(p);
          else
            all.push(p);
        }
      };
      walk(session);
      const manifest = all.map((p) => {
        const data = fs.readFileSync(p);
        return {
          path: path.relative(session, p).split(path.sep).join('/'),
          size_bytes: data.length,
          sha256: crypto.createHash('sha256').update(data).digest('hex'),
        };
      });
      const started = await client.call('sessions', 'StartUpload', {files: manifest});
      const first = fs.readFileSync(path.join(session, manifest[0].path));
      const half = first.subarray(0, first.length >> 1);
      await new Promise((resolve, reject) => {
        const call = client.sessions.UploadFiles(
            client.metadata(), (err, s) => (err ? reject(err) : resolve(s)));
        call.write({upload_id: started.upload_id, path: manifest[0].path, offset: 0, data: half});
        call.end();
      });
      const total = manifest.reduce((n, f) => n + f.size_bytes, 0);
      // The simulator's truth and the ship's documents stay on this machine.
      for (const beside of ['truth', 'ihm']) {
        fs.mkdirSync(path.join(session, beside));
        fs.writeFileSync(path.join(session, beside, 'x.bin'), Buffer.alloc(1 << 20));
      }
      const reports = [];
      committed = await client.upload(session, (sent) => reports.push(sent));
      assert.ok(committed.session_id && committed.job_id, JSON.stringify(committed));
      assert.strictEqual(reports[0], first.length, 'the first chunk completes the held file');
      assert.strictEqual(reports[reports.length - 1], total, 'truth/ and ihm/ are not sent');
    });

    let session_reply;
    await check('the job is followed to success', async () => {
      const seen = [];
      const last = await client.watchJob(committed.job_id, (job) => seen.push(job.state));
      assert.strictEqual(last.state, 'succeeded', JSON.stringify(last));
      assert.ok(seen.length >= 1);
      session_reply = await client.getSession(committed.session_id);
      assert.strictEqual(session_reply.state, 'ready');
      assert.ok(session_reply.map.point_count > 1000, `${session_reply.map.point_count} points`);
    });

    await check(
        'PointsInRegion over the map\'s bounds returns every point, inside them', async () => {
          const m = session_reply.map;
          const lo = [m.bounds_min_m.x, m.bounds_min_m.y, m.bounds_min_m.z];
          const hi = [m.bounds_max_m.x, m.bounds_max_m.y, m.bounds_max_m.z];
          const pts = await client.pointsInRegion(
              committed.session_id, lo.map((v) => v - 0.01), hi.map((v) => v + 0.01));
          assert.strictEqual(pts.count, m.point_count);
          assert.strictEqual(pts.truncated, false);
          for (let i = 0; i < pts.xyz_m.length; ++i)
            assert.ok(pts.xyz_m[i] >= lo[i % 3] - 0.02 && pts.xyz_m[i] <= hi[i % 3] + 0.02);
          const half = await client.pointsInRegion(committed.session_id, lo, hi, 100);
          assert.strictEqual(half.count, 100);
          assert.strictEqual(half.truncated, true);
        });

    await check(
        'an unknown session -> NOT_FOUND; a session without gas -> FAILED_PRECONDITION',
        async () => {
          await expectCode('NOT_FOUND', client.getSession('no-such-session'));
          await expectCode(
              'NOT_FOUND', client.pointsInRegion('no-such-session', [0, 0, 0], [1, 1, 1]));
          const e =
              await expectCode('FAILED_PRECONDITION', client.gasHotspots(committed.session_id));
          assert.match(e.details, /no gas layer/);
        });

    await check('hazmap-report.js --json reports the map and the absent layers', async () => {
      const out = childProcess
                      .execFileSync(
                          process.execPath,
                          [
                            path.join(clientDir, 'hazmap-report.js'), '--server', address,
                            '--token', token, '--json', committed.session_id
                          ])
                      .toString();
      const r = JSON.parse(out);
      assert.strictEqual(r.session.map.point_count, session_reply.map.point_count);
      assert.match(r.classes.absent, /no label layer/);
      assert.match(r.gas.absent, /no gas layer/);
      assert.match(r.ihm.absent, /has no frame defined/);
      const bad = childProcess.spawnSync(
          process.execPath,
          [path.join(clientDir, 'hazmap-report.js'), '--server', address, '--json', 'x']);
      assert.strictEqual(bad.status, 1);
      assert.strictEqual(JSON.parse(bad.stdout.toString()).error.code, 'UNAUTHENTICATED');
    });
    client.close();
    anonymous.close();

    await check('TLS: a client given the CA is served; a plaintext one is not', async () => {
      const cert = path.join(tmp, 'cert.pem'), key = path.join(tmp, 'key.pem');
      childProcess.execFileSync(
          'openssl',
          [
            'req',
            '-x509',
            '-newkey',
            'rsa:2048',
            '-nodes',
            '-days',
            '1',
            '-subj',
            '/CN=localhost',
            '-addext',
            'subjectAltName=IP:127.0.0.1,DNS:localhost',
            '-keyout',
            key,
            '-out',
            cert,
          ],
          {stdio: 'ignore'});
      tlsServer = await startServer(
          tmp, 'tls', ['--insecure-no-auth', '--tls-cert', cert, '--tls-key', key]);
      const secure = new Hazmap(
          tlsServer.address, {tlsCaPem: fs.readFileSync(cert), tlsServerName: 'localhost'});
      const plain = new Hazmap(tlsServer.address, {timeoutS: 3});
      try {
        assert.strictEqual(await secure.health(), true);
        assert.deepStrictEqual(await secure.listSessions(), []);
        await expectCode('UNAVAILABLE', plain.listSessions());
      } finally {
        secure.close();
        plain.close();
      }
    });
  } finally {
    for (const s of [server, tlsServer].filter(Boolean)) {
      s.proc.kill('SIGTERM');
      await new Promise((r) => s.proc.on('exit', r));
    }
    fs.rmSync(tmp, {recursive: true, force: true});
  }
  console.log(failures ? `${failures} failed` : 'node client: all checks passed');
  return failures ? 1 : 0;
}

main().then((code) => process.exit(code), (e) => {
  console.error(e);
  process.exit(1);
});

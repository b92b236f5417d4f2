#!/usr/bin/env node
'use strict';
// What a planner asks of one session: its map, the classes its images found,
// the gas hotspots, and its ship's inventory (IHM) against what was seen, as
// text or one JSON object (--json). With --upload DIR it first uploads a
// session directory and follows its processing job.
const fs = require('fs');
const {Hazmap} = require('./hazmap');

const USAGE = 'usage: hazmap-report.js [--server HOST:PORT] [--token T] [--tls-ca FILE] ' +
    '[--json] (SESSION_ID | --upload DIR)';

function parseArgs(argv) {
  const a = {
    server: process.env.HAZMAP_SERVER || '127.0.0.1:50051',
    token: process.env.HAZMAP_TOKEN || '',
    json: false,
  };
  for (let i = 0; i < argv.length; ++i) {
    const k = argv[i];
    const value = () => {
      if (i + 1 >= argv.length) throw new Error(`${k} needs a value`);
      return argv[++i];
    };
    if (k === '--server')
      a.server = value();
    else if (k === '--token')
      a.token = value();
    else if (k === '--tls-ca')
      a.tlsCa = value();
    else if (k === '--upload')
      a.upload = value();
    else if (k === '--json')
      a.json = true;
    else if (k === '--help' || k === '-h')
      a.help = true;
    else if (k.startsWith('--'))
      throw new Error(`unknown option ${k}`);
    else if (a.session)
      throw new Error(`one session only (got ${a.session} and ${k})`);
    else
      a.session = k;
  }
  if (!a.help && !a.session === !a.upload) throw new Error('give a SESSION_ID or --upload DIR');
  return a;
}

// A layer the session lacks is reported as absent, not as a failure.
async function optional(promise) {
  try {
    return await promise;
  } catch (e) {
    if (e.code === 'FAILED_PRECONDITION' || e.code === 'NOT_FOUND') return {absent: e.details};
    throw e;
  }
}

const fmt = (v) => v.toFixed(2);
const pct = (f) => `${(100 * f).toFixed(0)}%`;
const vec = (v) => `(${fmt(v.x)}, ${fmt(v.y)}, ${fmt(v.z)})`;

// The ship's IHM in a few numbers: items, those with evidence, those whose
// place is unknown, and the hazards seen that no item lists.
function summariseIhm(answer) {
  const items = answer.items;
  return {
    items: items.length,
    with_evidence: items.filter((h) => h.evidence.length > 0).length,
    unresolved: items.filter((h) => !h.location.resolved).length,
    unlisted: answer.unlisted.map(
        (o) => (
            {kind: o.kind, what: o.kind === 'hotspot' ? o.species : o.class_name, where: o.where})),
  };
}

function printText(r) {
  const s = r.session, m = s.map;
  console.log(
      `session ${s.session_id}: ship ${s.ship}, ${s.name}, ${s.state}, ` +
      `${s.frame_count} frames`);
  if (m.available) {
    console.log(
        `  map: ${m.point_count} points, ${vec(m.bounds_min_m)} to ` +
        `${vec(m.bounds_max_m)} m, stages ${m.stages.join(' > ')}`);
  }
  if (r.classes.absent) {
    console.log(`  classes: none (${r.classes.absent})`);
  } else {
    console.log(`  classes (${r.classes.classes.length}):`);
    for (const c of r.classes.classes) {
      const area = c.voxels * r.classes.voxel_m * r.classes.voxel_m;
      console.log(
          `    ${c.name.padEnd(16)} ~${fmt(area)} m2, ${c.points} points, ` +
          `${c.instances} instances, confidence ${fmt(c.mean_confidence)}`);
    }
  }
  if (r.gas.absent) {
    console.log(`  gas: none (${r.gas.absent})`);
  } else {
    console.log(`  gas hotspots (${r.gas.hotspots.length}):`);
    for (const h of r.gas.hotspots) {
      const unit = (r.gas.species.find((g) => g.name === h.species) || {}).unit || '';
      console.log(
          `    ${h.species} #${h.rank}: peak ${fmt(h.peak_value)} ${unit} at ` +
          `${vec(h.peak_cell_m)}, source ${vec(h.source_m)} +- ` +
          `${fmt(h.source_uncertainty_m)} m, confidence ${fmt(h.confidence)}`);
    }
  }
  if (r.ihm.absent) {
    console.log(`  IHM: none (${r.ihm.absent})`);
  } else {
    const i = r.ihm;
    console.log(
        `  IHM of ship ${s.ship}: ${i.items} items, ${i.with_evidence} with evidence, ` +
        `${i.unresolved} not placed, ${i.unlisted.length} hazards seen that it does not list`);
    for (const u of i.unlisted) console.log(`    unlisted ${u.kind} ${u.what}: ${u.where}`);
  }
}

async function main() {
  let args;
  try {
    args = parseArgs(process.argv.slice(2));
  } catch (e) {
    console.error(`hazmap-report: ${e.message}\n  ${USAGE}`);
    return 2;
  }
  if (args.help) {
    console.log(USAGE);
    return 0;
  }
  const client = new Hazmap(args.server, {
    token: args.token,
    tlsCaPem: args.tlsCa ? fs.readFileSync(args.tlsCa) : undefined,
  });
  try {
    let sessionId = args.session;
    if (args.upload) {
      // One status line on stderr, rewritten in place (stdout stays clean).
      const status = (text) => args.json || process.stderr.write(`\r${text.padEnd(72)}`);
      const committed = await client.upload(
          args.upload, (sent, total, file) => status(`upload ${pct(sent / total)} ${file}`));
      status('uploaded');
      await client.watchJob(
          committed.job_id, (job) => status(`${job.state} ${pct(job.fraction)} ${job.stage}`));
      if (!args.json) process.stderr.write('\n');
      sessionId = committed.session_id;
    }
    const session = await client.getSession(sessionId);
    const report = {
      session,
      classes: await optional(client.classSummary(sessionId)),
      gas: await optional(client.gasHotspots(sessionId)),
      ihm: await optional(
          client.queryHazards({ship: session.ship, include_unresolved: true}).then(summariseIhm)),
    };
    if (args.json)
      console.log(JSON.stringify(report));
    else
      printText(report);
    return 0;
  } catch (e) {
    if (args.json)
      console.log(JSON.stringify({error: {code: e.code, message: e.details}}));
    else
      console.error(`hazmap-report: ${e.message}`);
    if (e.code === 'UNAVAILABLE')
      console.error('  is hazmapd running? set --server or HAZMAP_SERVER');
    if (e.code === 'UNAUTHENTICATED') console.error('  pass --token or set HAZMAP_TOKEN');
    return 1;
  } finally {
    client.close();
  }
}

main().then((code) => process.exit(code));

// The browser app end to end, in Debian's Chromium (WebGL2 fallback: no WebGPU flag): the
// demo runs on load and meets the synthetic accuracy bound; a real Vicon trial with its
// static trial fills the marker table with finite errors; a synthetic gait with a hidden shank
// draws its joints dotted where they were not measured; a damaged file shows the reader's
// message and the next file works; the main thread keeps running during a reconstruction;
// Cancel stops a run at once; the exported bundle opens again without recomputing; keys move
// the time cursor; nothing leaves the origin. Prints the in-browser benchmark (the 10 s
// throw from drop to summary) and the page's time to interactive.
import { after, afterEach, before, describe, test } from 'node:test';
import assert from 'node:assert/strict';
import { existsSync, readFileSync, writeFileSync } from 'node:fs';
import { execFileSync } from 'node:child_process';
import { foreignRequests, launch, openPage, shots, startServer, root } from './harness.mjs';

const shared = `${root}../shared/c3d`;
let server;
let browser;
before(async () => {
  server = await startServer();
  browser = await launch({ webgpu: false });
});
after(async () => {
  await browser?.close();
  await server?.stop();
});
// A test that failed before closing its page leaves it running (a reconstruction, software-
// rendered playback): close whatever is left, so one failure does not starve the next tests.
afterEach(async () => {
  for (const context of browser?.contexts() ?? []) await context.close();
});

async function summaryRms(page, timeout = 60_000) {
  await page.waitForFunction(() => /\d/.test(document.querySelector('[data-testid="summary-rms-mm"]').textContent), null, { timeout });
  return Number(await page.getByTestId('summary-rms-mm').textContent());
}

/** The page's start-up is over: the worker answers and the 3D view has compiled its shaders
 * (WebGL compiles on the main thread; on a cold machine that takes a few hundred ms). */
async function started(page) {
  await page.evaluate(() => window.markerspace.ready());
  await page.waitForFunction(() => !/starting/.test(document.querySelector('[data-testid="view-backend"]').textContent), null, { timeout: 60_000 });
}

async function markerRows(page) {
  return page.$$eval('[data-testid="marker-table"] tbody tr', (rows) => rows.map((r) => [...r.cells].map((c) => c.textContent)));
}

/** Picks a marker that has filled samples and returns what its error plot draws: the series'
 * labels, and how many points the measured and the filled series hold, with the summary's
 * counts of each. */
async function filledErrorPlot(page) {
  const name = await page.evaluate(() => Object.entries(window.markerspace.state.results.summary.markers).find(([, s]) => s.filled_frames > 0)?.[0]);
  assert.ok(name, 'the trial has a marker with filled samples');
  await page.getByTestId('marker-pick').selectOption(name);
  return page.evaluate((n) => {
    const { state } = window.markerspace;
    const u = state.plots.error;
    const count = (k) => u.data[k].filter((v) => v !== null).length;
    const s = state.results.summary.markers[n];
    return { name: n, labels: u.series.slice(1).map((x) => x.label), measured: count(1), filled: count(2), valid_frames: s.valid_frames, filled_frames: s.filled_frames };
  }, name);
}

/** The 3D view drawn now: the luminance of its top-left corner (the background) and how
 * many pixels have the ground reactions' purple. */
async function viewPixels(page) {
  return page.evaluate(() => {
    const v = window.markerspace.view();
    v.drawNow();
    const c = document.createElement('canvas');
    c.width = v.canvas.width; c.height = v.canvas.height;
    const g = c.getContext('2d');
    g.drawImage(v.canvas, 0, 0);
    const d = g.getImageData(0, 0, c.width, c.height).data;
    let purple = 0;
    for (let i = 0; i < d.length; i += 4) if (d[i] > 100 && d[i + 2] > 130 && d[i + 1] < 0.6 * d[i]) purple++;
    const k = (2 * c.width + 2) * 4;
    return { corner: 0.3 * d[k] + 0.59 * d[k + 1] + 0.11 * d[k + 2], purple };
  });
}

describe('the browser app', () => {
  test('opens on the demo throw and reconstructs it within the synthetic accuracy bound', { timeout: 180_000 }, async () => {
    const { page, problems, requests } = await openPage(browser, server.url);
    const rms = await summaryRms(page);
    assert.ok(rms > 0 && rms < 3, `demo marker RMS ${rms} mm (bound 3 mm)`);
    const rows = await markerRows(page);
    assert.equal(rows.length, 40, 'one row per tracked marker');
    assert.match(await page.getByTestId('trial-name').textContent(), /demo_throw\.c3d \(\+ static demo_throw_static\.c3d\)/);
    // Keys move the shared time cursor.
    await page.locator('body').click({ position: { x: 5, y: 5 } });
    await page.keyboard.press('End');
    const last = await page.getByTestId('time').textContent();
    await page.keyboard.press('ArrowLeft');
    assert.notEqual(await page.getByTestId('time').textContent(), last);
    await page.keyboard.press('Home');
    assert.match(await page.getByTestId('time').textContent(), /^0\.000 s · frame 0$/);
    // Sorting by name.
    await page.locator('[data-sort="name"]').click();
    const names = (await markerRows(page)).map((r) => r[0]);
    assert.deepEqual(names, [...names].sort((a, b) => a.localeCompare(b)), 'sorted by name, ascending');
    // A marker's filled samples are drawn apart from its measured ones, as the summary counts them.
    const plot = await filledErrorPlot(page);
    assert.deepEqual(plot.labels, ['error', 'filled (not counted)'], JSON.stringify(plot));
    assert.equal(plot.measured, plot.valid_frames, JSON.stringify(plot));
    assert.equal(plot.filled, plot.filled_frames, JSON.stringify(plot));
    // A throw on the spot: the view stays where it was fitted.
    assert.equal(await page.getByTestId('follow').isChecked(), false, 'follow stays off for a throw on the spot');
    await page.screenshot({ path: `${shots}/app-demo.png` });
    // The system's dark theme: the page and the 3D view's background go dark together.
    const corner = async () => (await viewPixels(page)).corner;
    const light = await corner();
    await page.emulateMedia({ colorScheme: 'dark' });
    await page.waitForFunction(() => getComputedStyle(document.body).backgroundColor !== 'rgb(255, 255, 255)');
    const dark = await corner();
    assert.ok(light > 200 && dark < 60, `the view's background: ${light.toFixed(0)} light, ${dark.toFixed(0)} dark`);
    await page.screenshot({ path: `${shots}/app-demo-dark.png` });
    await page.emulateMedia({ colorScheme: 'light' });
    assert.deepEqual(problems, [], 'console errors');
    assert.deepEqual(foreignRequests(requests, server.url), [], 'requests to other hosts');
    await page.close();
  });

  test('a real trial with its static trial fills the table with finite errors', { timeout: 180_000, skip: !existsSync(`${shared}/pig_gait.c3d`) && 'no ../shared/c3d' }, async () => {
    const { page, problems } = await openPage(browser, `${server.url}?nodemo`);
    await page.evaluate(() => window.markerspace.ready());
    // While the run goes on, the ground reactions stream in with the frames (the view draws
    // them as it plays): the run's live results are kept (every assignment to state.live is
    // seen), to hold against the final ones.
    await page.evaluate(() => {
      const { state } = window.markerspace;
      let live = state.live;
      Object.defineProperty(state, 'live', {
        configurable: true,
        get: () => live,
        set: (v) => { live = v; if (v) window.streamedLive = v; },
      });
      // Whether the angle and torque plots were drawn while the run went on.
      window.livePlots = {};
      for (const id of ['plot-angles', 'plot-torques']) {
        new MutationObserver(() => {
          const el = document.querySelector(`[data-testid="${id}"]`);
          if (state.results?.live && el.querySelector('.uplot canvas')) window.livePlots[id] = el.querySelector('.u-title')?.textContent;
        }).observe(document.querySelector(`[data-testid="${id}"]`), { childList: true, subtree: true });
      }
    });
    // Static first on purpose: the page must tell which is which from the contents.
    await page.getByTestId('file-input').setInputFiles([`${shared}/pig_static.c3d`, `${shared}/pig_gait.c3d`]);
    const rms = await summaryRms(page);
    const streamed = await page.evaluate(() => {
      const r = window.markerspace.state.results;
      const l = window.streamedLive;
      let worst = 0;
      let peak = 0;
      let unlike = 0;
      for (let k = 0; k < r.grf.length; k++) {
        const [a, b] = [l.grf?.[k], r.grf[k]];
        if (Number.isFinite(b) !== Number.isFinite(a)) unlike++;
        else if (Number.isFinite(b)) worst = Math.max(worst, Math.abs(a - b));
        if (k % 6 === 2) peak = Math.max(peak, b);
      }
      // The angles, torques and powers streamed are the results' (the same numbers, as float32).
      const differ = (a, b) => a.length !== b.length || a.some((v, k) => !(v === b[k] || (Number.isNaN(v) && Number.isNaN(b[k]))));
      return {
        done: l.done, frames: r.frames, feet: l.grfFeet, finalFeet: r.grfFeet, length: l.grf?.length, finalLength: r.grf.length, worst, peak, unlike,
        angleNames: l.angleNames.join() === r.angleNames.join() && l.angleNames.length > 30,
        torqueNames: l.torqueNames.join() === r.torqueNames.join() && l.torqueNames.length > 30,
        anglesDiffer: differ(l.angles, r.angles), torquesDiffer: differ(l.torques, r.torques),
        powerNames: l.powerNames.join() === r.powerNames.join() && l.powerNames.length > 10, powersDiffer: differ(l.powers, r.powers),
        livePlots: window.livePlots, provisional: l.provisional, massKg: l.massKg, mass: r.summary.mass_kg,
      };
    });
    assert.ok(streamed.angleNames && streamed.torqueNames && !streamed.anglesDiffer && !streamed.torquesDiffer, `angles and torques streamed: ${JSON.stringify(streamed)}`);
    assert.ok(streamed.powerNames && !streamed.powersDiffer, `joint powers streamed: ${JSON.stringify(streamed)}`);
    assert.deepEqual(streamed.livePlots, { 'plot-angles': 'joint angles', 'plot-torques': 'joint torques' }, 'the angle and torque plots drawn while the run went on');
    assert.ok(streamed.provisional === false && streamed.massKg === streamed.mass, `the file's mass, one pass: ${JSON.stringify(streamed)}`);
    assert.deepEqual(streamed.feet, streamed.finalFeet);
    assert.ok(streamed.done === streamed.frames && streamed.length === streamed.finalLength && streamed.peak > 300, `ground reactions streamed: ${JSON.stringify(streamed)}`);
    assert.ok(streamed.unlike === 0 && streamed.worst < 1e-3 * streamed.peak, `streamed against the results' ground reactions: ${JSON.stringify(streamed)}`);
    // The run's notes are on the page: no GENDER in these files, so the male table is assumed.
    const notes = page.getByTestId('run-warnings');
    assert.ok(await notes.isVisible(), 'run notes shown');
    const texts = await notes.locator('li').allTextContents();
    assert.ok(texts.some((t) => /male table/.test(t)), texts.join(' | '));
    // Its two force platforms are applied to the feet, and the residual is also given over
    // single support on them.
    assert.match(await page.getByTestId('summary-ground').textContent(), /ground reactions: 2 contacts \(plates 1, 2\) · pelvis residual \d+ % of the weight, \d+ % in single support on the plates \(\d+ frames\)/);
    const rows = await markerRows(page);
    assert.ok(rows.length >= 30, `${rows.length} markers`);
    for (const r of rows) {
      assert.ok(Number.isFinite(Number(r[2])), `${r[0]} RMS "${r[2]}"`);
      assert.ok(Number.isFinite(Number(r[3].replace(/^\S+\s/, ''))), `${r[0]} max "${r[3]}"`);
    }
    // The subject walks across the lab: the view follows the pelvis by itself, and at the
    // last frame the pelvis is still in the middle of the view.
    assert.ok(await page.getByTestId('follow').isChecked(), 'follow turned on for a walk');
    assert.match(await page.locator('label', { has: page.getByTestId('follow') }).getAttribute('title'), /on by itself: the pelvis travels \d+\.\d m/);
    const last = await page.evaluate(() => {
      const ms = window.markerspace;
      ms.setPlaying(false);
      ms.setFrame(ms.state.results.frames - 1);
      const r = ms.state.results;
      const at = (name) => ms.view().markerOnScreen(r.markerNames.indexOf(name));
      const box = document.querySelector('[data-testid="view"]').getBoundingClientRect();
      return { lasi: at('LASI'), rasi: at('RASI'), w: box.width, h: box.height };
    });
    for (const p of [last.lasi, last.rasi]) {
      assert.ok(p && Math.abs(p.x - last.w / 2) < last.w / 4 && Math.abs(p.y - last.h / 2) < last.h / 3, `the pelvis at the last frame: ${JSON.stringify(last)}`);
    }
    await page.screenshot({ path: `${shots}/app-pig-gait-last.png` });
    // The ground reactions applied, per foot: their vertical peaks are the contacts' (low-
    // passed), and at the left foot's peak the view draws its arrow (purple pixels that go
    // when "forces" is unticked).
    const grf = await page.evaluate(() => {
      const r = window.markerspace.state.results;
      const feet = r.grfFeet.length;
      const peak = r.grfFeet.map((_, k) => {
        let best = [0, -1];
        for (let f = 0; f < r.frames; f++) { const z = r.grf[(f * feet + k) * 6 + 2]; if (z > best[0]) best = [z, f]; }
        return best;
      });
      return { feet: r.grfFeet, peak, contacts: r.summary.ground_reactions.map((c) => [c.body, c.peak_n]), plates: r.summary.force_platforms.length };
    });
    assert.deepEqual(grf.feet, ['calcaneus_l', 'calcaneus_r']);
    assert.equal(grf.plates, 2);
    for (const [body, peak] of grf.contacts) {
      const mine = grf.peak[grf.feet.indexOf(body)][0];
      assert.ok(Math.abs(mine - peak) < 0.06 * peak, `${body}: ${mine.toFixed(0)} N against the contact's ${peak.toFixed(0)} N`);
    }
    const purple = async (p = page) => (await viewPixels(p)).purple;
    await page.evaluate((f) => window.markerspace.setFrame(f), grf.peak[0][1]);
    const withForces = await purple();
    await page.screenshot({ path: `${shots}/app-pig-gait-forces.png` });
    await page.getByTestId('show-forces').uncheck();
    const without = await purple();
    await page.getByTestId('show-forces').check();
    assert.ok(withForces > 60 && without < withForces / 10, `force-coloured pixels: ${withForces} with the arrows, ${without} without`);
    // The torque plot offers them too, in N: the left foot's vertical force peaks as above.
    const torquesBefore = await page.getByTestId('torque-pick').evaluate((s) => [...s.selectedOptions].map((o) => o.value));
    await page.getByTestId('torque-pick').selectOption(['ground_force_l_vz']);
    const vz = await page.evaluate(() => {
      const u = window.markerspace.state.plots.torques;
      return { axis: u.axes[1].label, max: Math.max(...u.data[1].filter((v) => v !== null)) };
    });
    assert.equal(vz.axis, 'N');
    assert.ok(Math.abs(vz.max - grf.peak[0][0]) < 1e-3 * grf.peak[0][0], `${vz.max} against ${grf.peak[0][0]}`);
    // And the joints' powers (W), as joint_powers.sto has them.
    await page.getByTestId('torque-pick').selectOption(['knee_l_z_moment', 'knee_l_power']);
    await page.waitForFunction(() => !!window.markerspace.state.results.files, null, { timeout: 60_000 });
    const power = await page.evaluate(async () => {
      const { state, fileText } = window.markerspace;
      const u = state.plots.torques;
      const lines = (await fileText('joint_powers.sto')).split('\n');
      const head = lines.indexOf('endheader') + 1;
      const k = lines[head].split('\t').indexOf('knee_l_power');
      const file = lines.slice(head + 1).filter((l) => l).map((l) => Number(l.split('\t')[k]));
      const plotted = u.data[2];
      return { axis: u.axes[1].label, legend: u.series[2].label, worst: Math.max(...file.map((v, f) => Math.abs(v - plotted[f]))), peak: Math.max(...file.map(Math.abs)) };
    });
    assert.equal(power.axis, 'N·m, W');
    assert.equal(power.legend, 'knee_l_power');
    assert.ok(power.peak > 10 && power.worst < 1e-3 * power.peak, JSON.stringify(power));
    await page.getByTestId('torque-pick').selectOption(torquesBefore);
    // The exported bundle carries them (grf.mot) and the plates (summary.json): reopened, the
    // same forces at the same frame, drawn again.
    await page.getByTestId('export').click();
    await page.waitForFunction(() => !document.querySelector('[data-testid="export-zip"]').disabled, null, { timeout: 60_000 });
    const [download] = await Promise.all([page.waitForEvent('download'), page.getByTestId('export-zip').click()]);
    const zip = `${shots}/pig_gait_bundle.zip`;
    await download.saveAs(zip);
    await page.getByTestId('export').click(); // closes the menu
    const grfOf = (p, f) => p.evaluate((frame) => {
      const r = window.markerspace.state.results;
      return { feet: r.grfFeet, at: Array.from(r.grf.subarray(frame * 12, frame * 12 + 12)) };
    }, f);
    const before = await grfOf(page, grf.peak[0][1]);
    const reopened = await openPage(browser, `${server.url}?nodemo`);
    await reopened.page.evaluate(() => window.markerspace.ready());
    await reopened.page.getByTestId('file-input').setInputFiles([zip]);
    await summaryRms(reopened.page);
    const after = await grfOf(reopened.page, grf.peak[0][1]);
    assert.deepEqual(after.feet, before.feet);
    before.at.forEach((v, k) => {
      // The centre of pressure is held in the file where the vertical force is under 20 N.
      if (Number.isFinite(v)) assert.ok(Math.abs(after.at[k] - v) < 1e-3 * Math.max(1, Math.abs(v)), `grf[${k}]: ${after.at[k]} against ${v}`);
    });
    await reopened.page.evaluate((f) => window.markerspace.setFrame(f), grf.peak[0][1]);
    assert.ok(await purple(reopened.page) > 60, 'the arrow drawn from the bundle');
    assert.deepEqual(reopened.problems, []);
    await reopened.page.close();
    await page.evaluate(() => window.markerspace.setFrame(0));
    await page.screenshot({ path: `${shots}/app-pig-gait.png` });
    // Its gait events give 2 left and 3 right strides: the angle and torque plots over the
    // gait cycle draw each chosen column over its side's strides, at 0–100 %.
    const events = await page.evaluate(() => window.markerspace.state.results.summary.events.map((e) => `${e.side} ${e.kind}`));
    assert.equal(events.filter((e) => e.endsWith('strike')).length, 7, events.join(', '));
    assert.equal(await page.getByTestId('plot-x').locator('option[value="cycle"]').textContent(), 'gait cycle (%, 5 strides)');
    // Its spatio-temporal parameters (Vicon's ANALYSIS in the file: 116.5 steps/min, 1.16 m/s).
    assert.match(await page.getByTestId('gait-parameters').locator('summary').textContent(), /^gait: 11[5-9] steps\/min, 1\.1\d m\/s \(2 left, 3 right strides\)$/);
    await page.getByTestId('gait-parameters').locator('summary').click();
    const cadence = await page.getByTestId('gait-parameters').locator('tbody tr').first().allTextContents();
    assert.match(cadence[0], /^cadence \(steps\/min\)11\d\.\d11\d\.\d$/);
    assert.equal(await page.getByTestId('gait-events-source').textContent(), "events: the file's (12 strikes and foot offs)");
    await page.getByTestId('plot-x').selectOption('cycle');
    await page.getByTestId('angle-pick').selectOption(['knee_angle_l', 'knee_angle_r', 'pelvis_tilt']);
    const cycle = await page.evaluate(() => {
      const u = window.markerspace.state.plots.angles;
      const rows = [...u.root.querySelectorAll('.u-legend .u-series')].filter((e) => e.style.display !== 'none').map((e) => e.textContent.trim());
      return { x: u.data[0].length, series: u.series.length - 1, legend: rows, knee: u.data[1] };
    });
    assert.equal(cycle.x, 101);
    // Left knee over 2 strides, right over 3, the pelvis over all 5.
    assert.equal(cycle.series, 10, JSON.stringify(cycle.legend));
    for (const l of ['knee_angle_l (2 left strides)', 'knee_angle_r (3 right strides)', 'pelvis_tilt (5 strides, right dashed)']) {
      assert.ok(cycle.legend.includes(l), `${l} in ${JSON.stringify(cycle.legend)}`);
    }
    // Moments per kilogram: the plotted values are the N·m ones over the body mass.
    const perKg = async (unit) => {
      await page.getByTestId('torque-unit').selectOption(unit);
      return page.evaluate(() => {
        const u = window.markerspace.state.plots.torques;
        return { axis: u.axes[1].label, v: u.data[1].find((x) => x !== null && x !== 0), mass: window.markerspace.state.results.summary.mass_kg };
      });
    };
    const [nm, kg] = [await perKg('abs'), await perKg('kg')];
    assert.deepEqual([nm.axis, kg.axis], ['N·m', 'N·m/kg']);
    assert.ok(Math.abs(kg.v * kg.mass - nm.v) < 1e-3 * Math.max(1, Math.abs(nm.v)), `${kg.v} × ${kg.mass} kg against ${nm.v}`);
    // The knee's swing peak after foot off (about 60 %).
    const peak = cycle.knee.indexOf(Math.max(...cycle.knee.filter((v) => v !== null)));
    assert.ok(peak > 60 && peak < 85, `left knee peak at ${peak} %`);
    await page.screenshot({ path: `${shots}/app-pig-gait-cycle.png` });
    assert.deepEqual(problems, []);
    await page.close();
  });

  test('a trial of clusters alone, without a static trial, is scaled from its clusters', { timeout: 180_000, skip: !existsSync(`${shared}/eb015pi.c3d`) && 'no ../shared/c3d' }, async () => {
    const { page, problems } = await openPage(browser, `${server.url}?nodemo`);
    await page.evaluate(() => window.markerspace.ready());
    await page.getByTestId('file-input').setInputFiles([`${shared}/eb015pi.c3d`]);
    // The trial panel names the clusters; the trial moves (measured on its clusters: with no
    // marker mapped by name it once looked static, and the page said so).
    await page.waitForFunction(() => /technical clusters, no landmarks: pelvis PV1–pv4, left thigh LTH1–LTH4/.test(document.querySelector('[data-testid="trial-facts"]').textContent), null, { timeout: 30_000 });
    const rms = await summaryRms(page);
    assert.ok(rms > 0 && rms < 10, `RMS ${rms} mm`);
    const max = Number(await page.getByTestId('summary-max-mm').textContent());
    assert.ok(max > 0 && max < 25, `max ${max} mm`);
    assert.equal(await page.getByTestId('error').isHidden(), true, await page.getByTestId('error-text').textContent());
    const texts = await page.getByTestId('run-warnings').locator('li').allTextContents();
    assert.ok(texts.some((t) => /^no landmarks and no static trial: the 26 cluster markers were told by their labels/.test(t)), texts.join(' | '));
    // PV3's excursion off the pelvis cluster (a ghost under its label) is left out, and said.
    assert.ok(texts.some((t) => /^samples far from where their cluster's other markers put them .* PV3 frame\(s\) /.test(t)), texts.join(' | '));
    const rows = await markerRows(page);
    assert.equal(rows.length, 26, rows.map((r) => r[0]).join());
    assert.match(await page.getByTestId('static-name').textContent(), /scaled to a static pose made from its clusters/);
    await page.screenshot({ path: `${shots}/app-clusters-alone.png` });
    assert.deepEqual(problems, []);
    await page.close();
  });

  // The native CLI that `npm test` builds before these tests (cargo test), for a synthetic
  // gait with a hidden shank.
  const cli = `${root}target/debug/markerspace`;
  test('a hidden shank\'s joints are drawn dotted where they were not measured', { timeout: 180_000, skip: !existsSync(cli) && 'no target/debug/markerspace (cargo build)' }, async () => {
    const trial = `${shots}/hidden-shank.c3d`;
    const stat = `${shots}/hidden-shank-static.c3d`;
    // 0.8 s to 1.2 s: frames 97–144 of the file (index 96 to 143), 48 frames.
    execFileSync(cli, ['synth', '--motion', 'gait', '--out', trial, '--static-out', stat, '--hide', 'RTIB,RANK,RHEE,RTOE@0.8-1.2'], { stdio: 'pipe' });
    const { page, problems } = await openPage(browser, `${server.url}?nodemo`);
    await page.evaluate(() => window.markerspace.ready());
    await page.getByTestId('file-input').setInputFiles([trial, stat]);
    await summaryRms(page);
    const spans = await page.evaluate(() => window.markerspace.state.results.summary.unmeasured);
    const hidden = spans.find((s) => s.why === 'hidden');
    assert.ok(hidden, JSON.stringify(spans));
    assert.deepEqual(hidden.frames, [97, 144]);
    assert.ok(hidden.segments.includes('tibia_r') && hidden.angles.includes('knee_angle_r') && hidden.torques.includes('knee_r_z_moment'), JSON.stringify(hidden));
    // What the angle and torque plots draw: each series' label, its points, and the file
    // frames of its first and last.
    const plotted = async (p) => {
      await p.getByTestId('angle-pick').selectOption(['knee_angle_l', 'knee_angle_r']);
      await p.getByTestId('torque-pick').selectOption(['knee_r_z_moment']);
      return p.evaluate(() => {
        const { state } = window.markerspace;
        const first = state.results.summary.first_frame;
        const of = (u) => u.series.slice(1).map((x, i) => {
          const d = u.data[i + 1];
          const at = d.map((v, f) => (v === null ? null : f + first)).filter((f) => f !== null);
          return { label: x.label, points: at.length, from: at[0], to: at[at.length - 1] };
        });
        return { angles: of(state.plots.angles), torques: of(state.plots.torques), frames: state.results.frames };
      });
    };
    const drawn = await plotted(page);
    const [left, right, dotted] = drawn.angles;
    assert.equal(drawn.angles.length, 3, JSON.stringify(drawn.angles));
    // The left knee was seen throughout: every frame solid.
    assert.deepEqual([left.label, left.points], ['knee_angle_l', drawn.frames]);
    // The right knee: solid but for the 48 hidden frames, which are dotted (and joined to the
    // solid samples either side).
    assert.deepEqual([right.label, right.points], ['knee_angle_r', drawn.frames - 48]);
    assert.deepEqual([dotted.label, dotted.points, dotted.from, dotted.to], ['not measured (dotted)', 50, 96, 145]);
    assert.deepEqual(drawn.torques.map((t) => [t.label, t.points]), [['knee_r_z_moment', drawn.frames - 48], ['not measured (dotted)', 50]]);
    await page.screenshot({ path: `${shots}/app-hidden-shank.png` });
    // The saved bundle, reopened, draws the same.
    await page.getByTestId('export').click();
    const [download] = await Promise.all([page.waitForEvent('download'), page.getByTestId('export-zip').click()]);
    const zip = `${shots}/hidden-shank.zip`;
    await download.saveAs(zip);
    const fresh = await openPage(browser, `${server.url}?nodemo`);
    await fresh.page.evaluate(() => window.markerspace.ready());
    await fresh.page.getByTestId('file-input').setInputFiles([zip]);
    await summaryRms(fresh.page);
    assert.deepEqual(await plotted(fresh.page), drawn);
    assert.deepEqual(problems, []);
    assert.deepEqual(fresh.problems, []);
    await fresh.page.close();
    await page.close();
  });

  test('a session: the static found among its trials, each reconstructed once and its results kept', { timeout: 180_000, skip: !existsSync(cli) && 'no target/debug/markerspace (cargo build)' }, async () => {
    // One subject (synth's default) walking and reaching, and its static trial.
    const [stat, gait, reach] = ['session-static', 'session-gait', 'session-reach'].map((n) => `${shots}/${n}.c3d`);
    execFileSync(cli, ['synth', '--motion', 'gait', '--duration', '2', '--out', gait, '--static-out', stat], { stdio: 'pipe' });
    execFileSync(cli, ['synth', '--motion', 'reach', '--duration', '2', '--out', reach], { stdio: 'pipe' });
    // And a file cut short: named in the banner, the others opened.
    const cut = `${shots}/session-cut.c3d`;
    writeFileSync(cut, readFileSync(gait).subarray(0, 3000));
    const { page, problems } = await openPage(browser, `${server.url}?nodemo`);
    await page.evaluate(() => window.markerspace.ready());
    // The static in the middle: told from its stillness; the first trial runs at once.
    await page.getByTestId('file-input').setInputFiles([gait, stat, cut, reach]);
    const gaitRms = await summaryRms(page);
    await page.waitForFunction(() => !document.querySelector('[data-testid="error"]').hidden, null, { timeout: 10_000 });
    assert.match(await page.getByTestId('error-text').textContent(), /^session-cut\.c3d not opened: .*byte/);
    await page.getByTestId('error-close').click();
    assert.match(await page.getByTestId('trial-name').textContent(), /trial: session-gait\.c3d \(\+ static session-static\.c3d\)/);
    assert.equal(await page.getByTestId('static-pick').inputValue(), '1');
    assert.equal(await page.getByTestId('static-pick').locator('option').count(), 4, 'none and the three files opened');
    const options = () => page.getByTestId('trial-pick').locator('option').allTextContents();
    assert.deepEqual(await options(), ['session-gait.c3d ✓', 'session-reach.c3d']);
    assert.equal(await page.getByTestId('run-all').textContent(), 'Reconstruct all (1 left)');
    // The rest of the session, one after the other.
    await page.getByTestId('run-all').click();
    await page.waitForFunction(() => document.querySelector('[data-testid="run-all"]').textContent === 'Reconstruct all (done)', null, { timeout: 120_000 });
    assert.match(await page.getByTestId('trial-name').textContent(), /trial: session-reach\.c3d/);
    assert.deepEqual(await options(), ['session-gait.c3d ✓', 'session-reach.c3d ✓']);
    const reachRms = Number(await page.getByTestId('summary-rms-mm').textContent());
    assert.ok(reachRms > 0 && reachRms < 3, `reach RMS ${reachRms} mm`);
    // The whole session's results in one zip, a folder per trial.
    await page.waitForFunction(() => !!window.markerspace.state.results.files, null, { timeout: 60_000 });
    await page.getByTestId('export').click();
    const [sessionZip] = await Promise.all([page.waitForEvent('download'), page.getByTestId('export-session').click()]);
    assert.equal(sessionZip.suggestedFilename(), 'session-static_session.zip');
    await sessionZip.saveAs(`${shots}/session.zip`);
    const zipText = readFileSync(`${shots}/session.zip`).toString('latin1');
    for (const n of ['session-gait/summary.json', 'session-reach/summary.json', 'session-gait/joint_angles.mot', 'session-reach/markers.trc']) assert.ok(zipText.includes(n), n);
    await page.getByTestId('export').click();
    // Back to the gait: its own results at once, not recomputed.
    const runs = await page.evaluate(() => window.markerspace.state.nextId);
    await page.getByTestId('trial-pick').selectOption({ label: 'session-gait.c3d ✓' });
    assert.match(await page.getByTestId('progress-text').textContent(), /kept, not recomputed/);
    assert.equal(Number(await page.getByTestId('summary-rms-mm').textContent()), gaitRms);
    assert.match(await page.getByTestId('results-of').textContent(), /^results of session-gait\.c3d \+ static session-static\.c3d$/);
    assert.equal(await page.evaluate(() => window.markerspace.state.nextId), runs, 'no message to the worker');
    await page.screenshot({ path: `${shots}/app-session.png` });
    assert.deepEqual(problems, []);
    await page.close();
  });

  test('a damaged file shows the reader\'s message and the next file works', { timeout: 180_000 }, async () => {
    const { page, problems } = await openPage(browser, `${server.url}?nodemo`);
    await page.evaluate(() => window.markerspace.ready());
    const good = await page.evaluate(async () => {
      const files = await window.markerspace.demoBytes(2.5);
      return Array.from(files[0].bytes);
    });
    const cut = `${shots}/truncated.c3d`;
    writeFileSync(cut, Buffer.from(good.slice(0, 3000)));
    await page.getByTestId('file-input').setInputFiles([cut]);
    await page.getByTestId('error').waitFor({ state: 'visible' });
    const msg = await page.getByTestId('error-text').textContent();
    assert.match(msg, /truncated\.c3d/);
    assert.match(msg, /byte|end|truncat|short/i, `message: ${msg}`);
    await page.screenshot({ path: `${shots}/app-damaged.png` });
    const whole = `${shots}/whole.c3d`;
    writeFileSync(whole, Buffer.from(good));
    await page.getByTestId('file-input').setInputFiles([whole]);
    const rms = await summaryRms(page);
    assert.ok(Number.isFinite(rms));
    assert.equal(await page.getByTestId('error').isHidden(), true, 'the banner clears');
    assert.equal(await page.getByTestId('results-of').textContent(), 'results of whole.c3d');
    // A trial whose run fails (an absurd mass) leaves the last results, and says whose they are.
    await page.fill('#mass', '-5');
    const other = `${shots}/other.c3d`;
    writeFileSync(other, Buffer.from(good));
    await page.getByTestId('file-input').setInputFiles([other]);
    await page.getByTestId('error').waitFor({ state: 'visible' });
    assert.match(await page.getByTestId('error-text').textContent(), /other\.c3d: body mass \(kg\) -5: expected 10 to 300/);
    assert.equal(Number(await page.getByTestId('summary-rms-mm').textContent()), rms, 'the last results stay');
    assert.match(await page.getByTestId('results-of').textContent(), /^results of whole\.c3d, not of the loaded other\.c3d$/);
    await page.fill('#mass', '');
    await page.getByTestId('run').click();
    await page.waitForFunction(() => /^results of other\.c3d$/.test(document.querySelector('[data-testid="results-of"]').textContent), null, { timeout: 60_000 });
    assert.deepEqual(problems, []);
    await page.close();
  });

  test('the page stays responsive during a run, and Cancel stops it at once', { timeout: 180_000 }, async () => {
    const { page, problems } = await openPage(browser, `${server.url}?nodemo`);
    await started(page);
    const gap = await page.evaluate(async () => {
      const files = await window.markerspace.demoBytes(10);
      let last = performance.now();
      let worst = 0;
      const timer = setInterval(() => {
        const now = performance.now();
        worst = Math.max(worst, now - last);
        last = now;
      }, 10);
      await window.markerspace.openBytes(files);
      clearInterval(timer);
      return worst;
    });
    console.log(`# main thread during a 10 s throw run: longest gap between 10 ms timer ticks ${gap.toFixed(0)} ms`);
    // A page that ran the reconstruction on its main thread would freeze for the whole run
    // (~1 s here). The page's own handlers take ≤ 18 ms per streamed chunk and ≤ 5 ms for the
    // results (measured with timers around them). The first chunk makes the skeleton and four
    // plots: since session 33 in three tasks, with uPlot and the view's shaders warmed while
    // the page starts, the longest gap is 80–150 ms here (it was 200–430 ms with the four
    // plots and the first mesh draw in one stretch: docs/decisions.md, "Session 33"). The
    // bound, 400 ms, leaves room for a loaded machine.
    assert.ok(gap < 400, `the main thread stalled for ${gap.toFixed(0)} ms during a run`);
    const before = await page.getByTestId('summary-rms-mm').textContent();
    // Cancel: start a 360 s throw (several seconds of work here, even at the two-rate law's
    // speed: a 40 s throw ended in 0.7 s, before the software-rendered playback, which draws
    // every 400 ms, had moved; a 180 s one, since session 17's faster trunk level, once
    // ended while a loaded machine's page waited for playback to move); once frames have
    // streamed in (the plots fill and playback runs while it works), cancel.
    const stopped = await page.evaluate(async () => {
      const files = await window.markerspace.demoBytes(360);
      const run = window.markerspace.openBytes(files);
      const text = document.querySelector('[data-testid="progress-text"]');
      const { state } = window.markerspace;
      const deadline = performance.now() + 30_000;
      while (!(state.live && state.live.done > 0)) {
        if (performance.now() > deadline) throw new Error('no frames streamed in 30 s');
        await new Promise((r) => setTimeout(r, 5));
      }
      // Playback starts with the first frames while the worker goes on; the wait ends by
      // 60 % of the run at the latest, so that Cancel always meets a running worker (on a
      // loaded machine the first chunks can come late in the run: session 19's CI saw the
      // run end during a 2 s wait for playback).
      const playDeadline = performance.now() + 2000;
      while (state.live && state.frame === 0 && state.live.done < 0.6 * state.live.frames && performance.now() < playDeadline) {
        await new Promise((r) => setTimeout(r, 5));
      }
      const streamed = { live: !!state.live, done: state.live?.done, frames: state.live?.frames, plot: !!document.querySelector('[data-testid="plot-error"] canvas'), playing: state.playing, frame: state.frame };
      const t0 = performance.now();
      document.querySelector('[data-testid="cancel"]').click();
      await run;
      return { ms: performance.now() - t0, text: text.textContent, streamed };
    });
    assert.ok(stopped.streamed.done < stopped.streamed.frames && stopped.streamed.plot, `frames streamed before the end: ${JSON.stringify(stopped.streamed)}`);
    assert.ok(stopped.streamed.playing && stopped.streamed.frame > 0, `playback runs while the worker does: ${JSON.stringify(stopped.streamed)}`);
    assert.equal(stopped.text, 'cancelled');
    assert.ok(stopped.ms < 100, `cancel took ${stopped.ms.toFixed(0)} ms`);
    assert.equal(await page.getByTestId('summary-rms-mm').textContent(), before, 'the earlier results stay');
    // The previous results stay, and the next run works.
    await page.getByTestId('run').click();
    await page.waitForFunction(() => /done/.test(document.querySelector('[data-testid="progress-text"]').textContent), null, { timeout: 60_000 });
    assert.deepEqual(problems, []);
    await page.close();
  });

  test('the exported bundle opens again without recomputing', { timeout: 180_000 }, async () => {
    const { page, problems } = await openPage(browser, server.url);
    const rms = await summaryRms(page);
    await page.getByTestId('export').click();
    const [download] = await Promise.all([
      page.waitForEvent('download'),
      page.getByTestId('export-zip').click(),
    ]);
    assert.equal(download.suggestedFilename(), 'demo_throw_reconstruction.zip');
    const zip = `${shots}/bundle.zip`;
    await download.saveAs(zip);
    assert.ok(readFileSync(zip).length > 10_000);
    // Its files deflated (the worker packs them), and sound for another reader: Python's
    // zipfile inflates every entry and checks its CRC.
    const python = existsSync(`${root}target/pyenv/bin/python`) ? `${root}target/pyenv/bin/python` : 'python3';
    const check = JSON.parse(execFileSync(python, ['-c', 'import json, sys, zipfile\nz = zipfile.ZipFile(sys.argv[1])\nprint(json.dumps({"bad": z.testzip(), "names": z.namelist(), "deflated": sum(i.compress_type == zipfile.ZIP_DEFLATED for i in z.infolist()), "size": sum(i.file_size for i in z.infolist()), "packed": sum(i.compress_size for i in z.infolist())}))', zip]).toString());
    assert.equal(check.bad, null, 'every entry inflates to its CRC');
    assert.ok(check.names.includes('qfrc_applied.csv') && check.names.includes('summary.json') && check.deflated === check.names.length, JSON.stringify(check));
    // (Level 1 deflates the numeric text to about 53 %.)
    assert.ok(check.packed < 0.7 * check.size, `deflated to ${check.packed} of ${check.size} bytes`);
    const fresh = await openPage(browser, `${server.url}?nodemo`);
    await fresh.page.evaluate(() => window.markerspace.ready());
    await fresh.page.getByTestId('file-input').setInputFiles([zip]);
    const again = await summaryRms(fresh.page);
    assert.equal(again, rms, 'the same summary');
    assert.match(await fresh.page.getByTestId('trial-name').textContent(), /saved reconstruction/);
    assert.match(await fresh.page.getByTestId('progress-text').textContent(), /not recomputed/);
    assert.equal((await markerRows(fresh.page)).length, 40);
    // The reopened bundle knows the filled samples from the summary.
    const plot = await filledErrorPlot(fresh.page);
    assert.equal(plot.filled, plot.filled_frames, JSON.stringify(plot));
    assert.equal(plot.measured, plot.valid_frames, JSON.stringify(plot));
    await fresh.page.screenshot({ path: `${shots}/app-bundle.png` });
    assert.deepEqual(problems, []);
    assert.deepEqual(fresh.problems, []);
    await fresh.page.close();
    await page.close();
  });

  test('a dropped hierarchy file sets the levels; a bad label override is named', { timeout: 180_000 }, async () => {
    const { page, problems } = await openPage(browser, `${server.url}?nodemo`);
    await page.evaluate(() => window.markerspace.ready());
    const levels = await page.evaluate(async () => {
      const files = await window.markerspace.demoBytes(1);
      const h = { levels: [['LASI', 'RASI', 'LPSI', 'RPSI', 'SACR'], ['LFIN', 'RFIN', 'LHEE', 'RHEE', 'LTOE', 'RTOE', 'C7', 'CLAV', 'LFRM']] };
      files.push({ name: 'my_hierarchy.json', bytes: new TextEncoder().encode(JSON.stringify(h)) });
      await window.markerspace.openBytes(files);
      return Object.fromEntries(Object.entries(window.markerspace.state.results.summary.markers).map(([k, v]) => [k, v.level]));
    });
    assert.equal(levels.LASI, 1);
    assert.equal(levels.CLAV, 2);
    assert.equal(levels.LKNE, undefined, 'markers left out of the file are not tracked');
    assert.match(await page.locator('#hierarchy option:checked').textContent(), /custom: my_hierarchy\.json \(2 levels\)/);
    await page.locator('details.settings summary').click();
    await page.locator('#mapping').fill('LASI L_ASIS');
    await page.getByTestId('run').click();
    await page.getByTestId('error').waitFor({ state: 'visible' });
    assert.match(await page.getByTestId('error-text').textContent(), /label override "LASI L_ASIS"/);
    await page.locator('#mapping').fill('');
    // An absurd structure refresh is named too (the page keeps working).
    await page.locator('#refresh').fill('-5');
    await page.getByTestId('run').click();
    await page.waitForFunction(() => /task structure refresh \(mm\) -5: expected 0 to 1000/.test(document.querySelector('[data-testid="error-text"]').textContent));
    await page.locator('#refresh').fill('');
    // One cut-off for all markers when asked: every marker at the cut-off above.
    await page.locator('#percutoff').selectOption('fixed');
    await page.getByTestId('run').click();
    await page.waitForFunction(() => window.markerspace.state.results?.summary?.settings?.condition?.filter?.residual_analysis === false, null, { timeout: 60_000 });
    const fixed = await page.evaluate(() => Object.values(window.markerspace.state.results.summary.markers).map((m) => m.cutoff_hz));
    assert.ok(fixed.length > 0 && fixed.every((c) => c === 15), `fixed cut-offs ${fixed}`);
    // Residual analysis with one cut-off per marker: nothing raised.
    await page.locator('#percutoff').selectOption('steady');
    await page.getByTestId('run').click();
    await page.waitForFunction(() => window.markerspace.state.results?.summary?.settings?.condition?.filter?.time_varying === false, null, { timeout: 60_000 });
    const steady = await page.evaluate(() => Object.values(window.markerspace.state.results.summary.markers));
    assert.ok(steady.every((m) => m.raised === undefined && m.cutoff_hz <= 15), JSON.stringify(steady.slice(0, 3)));
    // By default each marker's cut-off by residual analysis, raised through a burst (in the
    // 1 s demo the throwing forearm's, LFRM: no gap's fill raises a cut-off): recorded with
    // the run, shown per marker.
    await page.locator('#percutoff').selectOption('');
    await page.getByTestId('run').click();
    await page.waitForFunction(() => window.markerspace.state.results?.summary?.settings?.condition?.filter?.time_varying === true, null, { timeout: 60_000 });
    const raised = await page.evaluate(() => Object.values(window.markerspace.state.results.summary.markers).filter((m) => m.raised).map((m) => m.raised.max_cutoff_hz / m.cutoff_hz));
    assert.ok(raised.length > 0 && raised.every((r) => r > 1), `raised: ${raised}`);
    const cutoffs = await page.evaluate(() => Object.values(window.markerspace.state.results.summary.markers).map((m) => m.cutoff_hz));
    assert.ok(cutoffs.length > 0 && cutoffs.every((c) => c >= 1 && c <= 15), `cut-offs ${cutoffs}`);
    assert.ok(cutoffs.some((c) => c < 15), `the noisy demo's slow markers get lower cut-offs: ${cutoffs}`);
    assert.match(await page.locator('[data-testid="marker-table"] tbody tr').first().getAttribute('title'), /low-passed at \d+\.\d Hz/);
    // Each marker's segment floor: the demo's markers are rigid on their segments (noise only).
    const lasi = await page.locator('[data-testid="marker-table"] tbody tr[data-marker="LASI"]').getAttribute('title');
    const floor = lasi.match(/on pelvis with [^:]+: no rigid segment carries them closer than (\d+\.\d) mm RMS/);
    assert.ok(floor && Number(floor[1]) < 2, lasi);
    const notes = await page.getByTestId('run-warnings').locator('li').allTextContents();
    assert.ok(notes.some((t) => /residual analysis: the tracked markers' cut-offs are/.test(t)), notes.join(' | '));
    await page.getByTestId('run-warnings').locator('summary').click();
    await page.screenshot({ path: `${shots}/app-residual-analysis.png` });
    await page.getByTestId('reset-settings').click();
    // A choice saved by an earlier version ("residual", before it became the default) does
    // not leave the list blank: the default shows.
    await page.evaluate(() => localStorage.setItem('markerspace.settings.v1', JSON.stringify({ residual_analysis: 'residual', max_step_mm: '8' })));
    await page.reload();
    await page.locator('#maxstep').waitFor({ state: 'attached' });
    await page.waitForFunction(() => document.querySelector('#maxstep').value === '8');
    assert.equal(await page.locator('#percutoff').evaluate((el) => el.selectedIndex), 0);
    assert.equal(await page.locator('#percutoff option:checked').textContent(), 'by residual analysis, raised in bursts');
    // Damaged entries (a value that parses to no object, a hierarchy without levels) are
    // ignored: the page starts with the defaults.
    await page.evaluate(() => {
      localStorage.setItem('markerspace.settings.v1', 'null');
      localStorage.setItem('markerspace.settings.v1.hierarchy', '{"levels":5}');
    });
    await page.reload();
    await page.evaluate(() => window.markerspace.ready());
    assert.equal(await page.locator('#percutoff').evaluate((el) => el.selectedIndex), 0);
    assert.equal(await page.locator('#hierarchy option[value="custom"]').evaluate((el) => el.disabled), true);
    await page.locator('details.settings summary').click();
    await page.getByTestId('reset-settings').click();
    assert.deepEqual(problems, []);
    await page.close();
  });

  test('benchmark: the synthetic 10 s throw from drop to summary, and page load', { timeout: 180_000 }, async () => {
    const t0 = Date.now();
    const { page } = await openPage(browser, `${server.url}?nodemo`);
    await page.evaluate(() => window.markerspace.ready());
    const interactive = await page.evaluate(() => performance.now());
    await started(page);
    const r = await page.evaluate(async () => {
      const files = await window.markerspace.demoBytes(10);
      const t = performance.now();
      await window.markerspace.openBytes(files);
      const s = window.markerspace.state.results.summary;
      return { seconds: (performance.now() - t) / 1000, duration: s.duration_s, core: s.realtime_factor };
    });
    console.log(`# in-browser benchmark: ${r.duration.toFixed(1)} s throw from drop to summary in ${r.seconds.toFixed(2)} s = ${(r.duration / r.seconds).toFixed(1)}× real time (core alone ${r.core.toFixed(1)}×); page interactive (worker ready) ${interactive.toFixed(0)} ms after navigation (${Date.now() - t0} ms with browser start)`);
    assert.ok(r.seconds > 0);
    await page.close();
  });
});

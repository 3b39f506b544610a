// motiond web view: the fleet table (GET /api/fleet every second) and
// live plots of one session (GET /api/sessions/{id}/watch, Server-Sent
// Events read with fetch() so the bearer token can be sent). Read-only;
// plain canvas drawing, no libraries.
'use strict';

(() => {
  const TOKEN_KEY = 'motion.token';
  const FLEET_PERIOD_MS = 1000;
  const WATCH_HZ = 25;
  const WINDOW_S = 10;
  const COLORS = { setpoint: '#1f6feb', measured: '#d9480f', phase: '#6f42c1', grid: '#e4e8ec', text: '#5b6672' };

  const $ = (id) => document.getElementById(id);
  let token = sessionStorage.getItem(TOKEN_KEY) || '';
  let fleetTimer = null;
  let watch = null;   // the session being plotted
  let dirty = false;  // new samples since the last drawing

  // ---- access -----------------------------------------------------------

  function authHeaders() {
    return token ? { Authorization: 'Bearer ' + token } : {};
  }

  function askToken(message) {
    clearTimeout(fleetTimer);
    $('login').hidden = false;
    $('login-error').textContent = message || '';
    $('token').focus();
    setStatus('a token is needed');
  }

  $('login').addEventListener('submit', (e) => {
    e.preventDefault();
    token = $('token').value.trim();
    sessionStorage.setItem(TOKEN_KEY, token);
    $('token').value = '';
    $('login').hidden = true;
    refreshFleet();
    if (watch && watch.failed) startWatch(watch.id);
  });

  // A refused call: 401 (no or bad token) and 403 (role too low) ask for
  // another token; returns true when it was one of those.
  async function refused(resp) {
    if (resp.status !== 401 && resp.status !== 403) return false;
    let message = resp.status === 401 ? 'token missing or not accepted' : 'this token may not view';
    try { message = (await resp.json()).error || message; } catch (_) { /* keep the default */ }
    askToken(message);
    return true;
  }

  function setStatus(text) { $('status').textContent = text; }

  // ---- formatting -------------------------------------------------------

  function num(x, digits) {
    if (x === null || x === undefined || !Number.isFinite(x)) return '–';
    return x.toFixed(digits);
  }

  function el(tag, text, cls) {
    const e = document.createElement(tag);
    if (text !== undefined) e.textContent = text;
    if (cls) e.className = cls;
    return e;
  }

  function linkText(r) {
    if (r.kind !== 'remote') return '–';
    if (!r.link) return r.connected ? 'connected' : 'not linked';
    const l = r.link;
    const age = l.last_state_age_s === null ? '–' : num(l.last_state_age_s * 1000, 0) + ' ms';
    return (l.connected ? 'up ' : 'down ') + num(l.states_per_s, 0) + '/s, age ' + age +
      ', gaps ' + l.sequence_gaps + ', dropped ' + l.setpoints_dropped;
  }

  // ---- the fleet table --------------------------------------------------

  async function refreshFleet() {
    clearTimeout(fleetTimer);
    try {
      const resp = await fetch('/api/fleet', { headers: authHeaders(), cache: 'no-store' });
      if (await refused(resp)) return;
      if (!resp.ok) {
        setStatus('fleet: HTTP ' + resp.status);
      } else {
        const fleet = await resp.json();
        renderFleet(fleet);
        setStatus('updated ' + new Date(fleet.unix_ms).toLocaleTimeString());
        $('who').textContent = fleet.caller.identity + ' (' + fleet.caller.role + ')';
      }
    } catch (e) {
      setStatus('daemon unreachable: ' + e.message);
    }
    fleetTimer = setTimeout(refreshFleet, FLEET_PERIOD_MS);
  }

  function sessionButton(id) {
    const b = el('button', id, 'session');
    b.type = 'button';
    b.dataset.session = id;
    if (watch && watch.id === id) b.classList.add('selected');
    b.addEventListener('click', () => choose(id));
    return b;
  }

  function renderFleet(fleet) {
    const body = $('robots').tBodies[0];
    const rows = [];
    const sessions = new Map();
    for (const r of fleet.robots) {
      const list = r.sessions.length ? r.sessions : [null];
      for (const s of list) {
        const tr = el('tr');
        tr.dataset.robot = r.name;
        tr.append(el('td', r.name), el('td', r.kind), el('td', linkText(r)));
        if (s) {
          sessions.set(s.id, s);
          const id = el('td');
          id.append(sessionButton(s.id));
          const state = el('td');
          state.append(el('span', s.state + (s.group ? ' (' + s.group + ')' : ''), 'state-' + s.state));
          tr.append(id, el('td', s.library + '@' + s.version), state, el('td', s.owner),
            el('td', num(s.stats.phase, 3), 'num'), el('td', String(s.stats.ticks), 'num'),
            el('td', String(s.stats.missed), 'num'), el('td', num(s.stats.lateness_p99_us, 0), 'num'),
            el('td', num(s.stats.tracking_error_max_rad, 4), 'num'));
        } else {
          tr.append(el('td', 'idle', 'muted'));
          for (let i = 0; i < 8; i++) tr.append(el('td', ''));
        }
        const f = r.last_fault;
        tr.append(el('td', f ? new Date(f.unix_ms).toLocaleTimeString() + ' ' + f.what : '–'));
        rows.push(tr);
      }
    }
    body.replaceChildren(...rows);

    const groups = $('groups').tBodies[0];
    $('groups-section').hidden = fleet.groups.length === 0;
    groups.replaceChildren(...fleet.groups.map((g) => {
      const tr = el('tr');
      const id = el('td');
      id.append(sessionButton(g.session_id));
      const members = g.members.map((m) =>
        m.robot + ' (' + num(m.offset_cycles, 2) + ', ' + num(m.phase_error_cycles, 4) + ')').join(', ');
      tr.append(el('td', g.name), id, el('td', g.state), el('td', num(g.phase, 3), 'num'), el('td', members));
      return tr;
    }));

    // The session chooser: the live sessions, the current one kept.
    const select = $('session');
    const want = watch ? watch.id : '';
    const options = [el('option', 'choose a session…')];
    options[0].value = '';
    for (const [id, s] of sessions) {
      const o = el('option', id + ' · ' + s.robot + ' · ' + s.library + '@' + s.version);
      o.value = id;
      options.push(o);
    }
    if (want && !sessions.has(want)) {
      const o = el('option', want + ' (ended)');
      o.value = want;
      options.push(o);
    }
    select.replaceChildren(...options);
    select.value = want;
  }

  $('session').addEventListener('change', (e) => { if (e.target.value) choose(e.target.value); });

  function choose(id) {
    if (watch && watch.id === id && !watch.ended && !watch.failed) return;
    history.replaceState(null, '', '#' + id);
    $('session').value = id;
    for (const b of document.querySelectorAll('button.session')) {
      b.classList.toggle('selected', b.dataset.session === id);
    }
    startWatch(id);
  }

  // ---- the session stream -------------------------------------------------

  function stopWatch() {
    if (watch) watch.abort.abort();
    watch = null;
  }

  function watchStatus(text) { $('watch-status').textContent = text; }

  async function startWatch(id) {
    stopWatch();
    const w = {
      id, abort: new AbortController(), samples: [], session: null,
      received: 0, lost: 0, ended: false, failed: false, canvases: [],
    };
    watch = w;
    $('joints').replaceChildren();
    $('events').replaceChildren();
    $('plots').dataset.samplesDrawn = '0';
    $('plots').dataset.lastTick = '-1';
    watchStatus('connecting to ' + id + '…');
    try {
      const resp = await fetch('/api/sessions/' + encodeURIComponent(id) + '/watch?rate_hz=' + WATCH_HZ,
        { headers: authHeaders(), signal: w.abort.signal, cache: 'no-store' });
      if (await refused(resp)) { w.failed = true; return; }
      if (!resp.ok) {
        let message = 'HTTP ' + resp.status;
        try { message = (await resp.json()).error || message; } catch (_) { /* keep it */ }
        w.failed = true;
        watchStatus(id + ': ' + message);
        return;
      }
      const reader = resp.body.getReader();
      const decoder = new TextDecoder();
      let buffer = '';
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        buffer += decoder.decode(value, { stream: true });
        let at;
        while ((at = buffer.indexOf('\n\n')) >= 0) {
          const block = buffer.slice(0, at);
          buffer = buffer.slice(at + 2);
          onEvent(w, block);
        }
      }
      if (!w.ended && watch === w) watchStatus(id + ': the stream closed');
    } catch (e) {
      if (e.name !== 'AbortError' && watch === w) {
        w.failed = true;
        watchStatus(id + ': stream failed: ' + e.message);
      }
    }
  }

  // One SSE event: `event:` and `data:` lines.
  function onEvent(w, block) {
    let name = 'message';
    const data = [];
    for (const line of block.split('\n')) {
      if (line.startsWith('event:')) name = line.slice(6).trim();
      else if (line.startsWith('data:')) data.push(line.slice(5).replace(/^ /, ''));
    }
    if (watch !== w || data.length === 0) return;
    const msg = JSON.parse(data.join('\n'));
    if (name === 'open') {
      w.session = msg.session;
      buildPlots(w);
      watchStatus(w.id + ' · ' + msg.session.robot + ' · ' + msg.session.library + '@' + msg.session.version +
        ' · ' + msg.rate_hz + ' samples/s');
    } else if (name === 'sample') {
      w.samples.push(msg);
      w.received += 1;
      w.lost = msg.lost;
      const oldest = msg.t - WINDOW_S;
      let cut = 0;
      while (cut < w.samples.length && w.samples[cut].t < oldest) cut++;
      if (cut > 0) w.samples.splice(0, cut);
      for (const ev of msg.events) addEvent(ev);
      if (!dirty) { dirty = true; requestAnimationFrame(draw); }
    } else if (name === 'end') {
      w.ended = true;
      watchStatus(w.id + ' ended (' + msg.state + ')');
    }
  }

  function addEvent(ev) {
    const list = $('events');
    list.prepend(el('li', new Date(ev.unix_ms).toLocaleTimeString() + ' ' + ev.kind));
    while (list.children.length > 8) list.lastChild.remove();
  }

  function buildPlots(w) {
    const holder = $('joints');
    holder.replaceChildren();
    w.canvases = w.session.dof_names.map((dof, j) => {
      const c = el('canvas', undefined, 'plot');
      c.dataset.dof = dof;
      const joint = w.session.joints[j];
      c.setAttribute('aria-label', dof === joint ? dof : dof + ' → ' + joint);
      holder.append(c);
      return c;
    });
  }

  // ---- drawing ------------------------------------------------------------

  // Sizes a canvas to its box at the screen's pixel ratio; returns its
  // 2D context in CSS pixels, with its width and height.
  function surface(canvas) {
    const ratio = window.devicePixelRatio || 1;
    const w = canvas.clientWidth;
    const h = canvas.clientHeight;
    if (canvas.width !== Math.round(w * ratio) || canvas.height !== Math.round(h * ratio)) {
      canvas.width = Math.round(w * ratio);
      canvas.height = Math.round(h * ratio);
    }
    const ctx = canvas.getContext('2d');
    ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
    ctx.clearRect(0, 0, w, h);
    return { ctx, w, h };
  }

  // Draws series over the time window [t0, t1] with y in [lo, hi]:
  // axes, ticks, a title and a legend. A series is { label, color, dash,
  // value(sample) }; a jump larger than `wrap` breaks its line.
  function plot(canvas, samples, t0, t1, lo, hi, title, series, wrap) {
    const { ctx, w, h } = surface(canvas);
    const left = 46, right = 8, top = 20, bottom = 18;
    const pw = w - left - right, ph = h - top - bottom;
    const x = (t) => left + (t - t0) / (t1 - t0) * pw;
    const y = (v) => top + (hi - v) / (hi - lo) * ph;
    ctx.font = '11px system-ui, sans-serif';
    ctx.lineWidth = 1;
    ctx.strokeStyle = COLORS.grid;
    ctx.fillStyle = COLORS.text;
    ctx.textBaseline = 'middle';
    for (const v of [lo, (lo + hi) / 2, hi]) {
      ctx.beginPath();
      ctx.moveTo(left, y(v));
      ctx.lineTo(left + pw, y(v));
      ctx.stroke();
      ctx.textAlign = 'right';
      ctx.fillText(v.toFixed(Math.abs(hi - lo) < 0.1 ? 3 : 2), left - 4, y(v));
    }
    ctx.textAlign = 'left';
    ctx.textBaseline = 'top';
    ctx.fillText(t0.toFixed(1) + ' s', left, top + ph + 4);
    ctx.textAlign = 'right';
    ctx.fillText(t1.toFixed(1) + ' s', left + pw, top + ph + 4);
    ctx.textAlign = 'left';
    ctx.textBaseline = 'alphabetic';
    // The legend at the right, the title at the left in what is left.
    let lx = left + pw;
    for (const s of series.slice().reverse()) {
      lx -= ctx.measureText(s.label).width;
      ctx.fillStyle = COLORS.text;
      ctx.fillText(s.label, lx, 13);
      lx -= 20;
      ctx.strokeStyle = s.color;
      ctx.setLineDash(s.dash || []);
      ctx.beginPath();
      ctx.moveTo(lx, 9);
      ctx.lineTo(lx + 16, 9);
      ctx.stroke();
      lx -= 12;
    }
    ctx.setLineDash([]);
    ctx.fillStyle = '#1d232a';
    let shown = title;
    while (shown.length > 4 && left + ctx.measureText(shown).width > lx - 8) shown = shown.slice(0, -2);
    ctx.fillText(shown === title ? title : shown + '…', left, 13);
    ctx.save();
    ctx.beginPath();
    ctx.rect(left, top, pw, ph);
    ctx.clip();
    ctx.lineWidth = 1.5;
    for (const s of series) {
      ctx.strokeStyle = s.color;
      ctx.setLineDash(s.dash || []);
      ctx.beginPath();
      let pen = false, prev = null;
      for (const sample of samples) {
        const v = s.value(sample);
        if (v === null || !Number.isFinite(v)) { pen = false; continue; }
        if (pen && wrap && Math.abs(v - prev) > wrap) pen = false;
        if (pen) ctx.lineTo(x(sample.t), y(v)); else ctx.moveTo(x(sample.t), y(v));
        pen = true;
        prev = v;
      }
      ctx.stroke();
    }
    ctx.restore();
    ctx.setLineDash([]);
  }

  function range(samples, pick) {
    let lo = Infinity, hi = -Infinity;
    for (const s of samples) {
      for (const v of pick(s)) {
        if (v !== null && Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
      }
    }
    if (!(hi >= lo)) return [-1, 1];
    const pad = Math.max((hi - lo) * 0.1, 0.01);
    return [lo - pad, hi + pad];
  }

  function draw() {
    dirty = false;
    const w = watch;
    if (!w || !w.session || w.samples.length === 0) return;
    const last = w.samples[w.samples.length - 1];
    const t1 = Math.max(last.t, WINDOW_S);
    const t0 = t1 - WINDOW_S;
    plot($('phase'), w.samples, t0, t1, 0, 2 * Math.PI, 'phase ' + num(last.phase, 3) + ' rad  ·  ' + last.state +
      (last.hold_cause ? ' (' + last.hold_cause + ')' : '') + (w.lost ? '  ·  lost ' + w.lost : ''),
      [{ label: 'phase', color: COLORS.phase, value: (s) => s.phase }], Math.PI);
    w.canvases.forEach((canvas, j) => {
      const [lo, hi] = range(w.samples, (s) => [s.setpoint[j], s.measured[j]]);
      const dof = w.session.dof_names[j];
      const joint = w.session.joints[j];
      const name = dof === joint ? dof : dof + ' → ' + joint;
      plot(canvas, w.samples, t0, t1, lo, hi, name + ' (rad)', [
        { label: 'setpoint ' + num(last.setpoint[j], 3), color: COLORS.setpoint, value: (s) => s.setpoint[j] },
        { label: 'measured ' + num(last.measured[j], 3), color: COLORS.measured, dash: [4, 3], value: (s) => s.measured[j] },
      ]);
    });
    // What a test (or a curious person) can read: samples drawn so far
    // and the newest tick on screen.
    $('plots').dataset.samplesDrawn = String(w.received);
    $('plots').dataset.lastTick = String(last.tick);
  }

  window.addEventListener('resize', () => { if (!dirty) { dirty = true; requestAnimationFrame(draw); } });

  // ---- start ----------------------------------------------------------------

  refreshFleet();
  const wanted = decodeURIComponent(location.hash.slice(1));
  if (/^s[0-9]+$/.test(wanted)) choose(wanted);
})();

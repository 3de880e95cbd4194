// kneebench live view: reads kneebenchd's event stream (/events, documented in
// kneebenchd(8), LIVE VIEW) and draws it with uPlot. Nothing here can send anything to
// the daemon: the page only listens.
"use strict";
(function () {
  const $ = (id) => document.getElementById(id);

  // Samples of the run being shown. Position is shown in mm, kept in m on the wire.
  const run = { gen: 0, id: "", duration: 0, t: [], F: [], x: [], xc: [], cycle: [] };
  // The force-displacement loop: samples of the latest gait cycle (cycle index >= 0),
  // and the cycle before it, whole, drawn faintly behind so a closed loop is always seen.
  const loop = { cycle: -1, x: [], F: [], prevX: [], prevF: [] };
  // What the tests (and a curious engineer with the console) can look at.
  const live = (window.kbLive = {
    events: 0, statusEvents: 0, samplesReceived: 0, dropped: 0, draws: 0, status: null, run: null,
    points: () => run.t.length, loopPoints: () => loop.x.length,
  });

  function size(el, h) {
    return { width: Math.max(300, el.clientWidth - 8), height: h };
  }
  const timeEl = $("plot-time"), loopEl = $("plot-loop");
  const timePlot = new uPlot({
    ...size(timeEl, 340),
    // The time axis spans the whole run from the start, so the trace visibly grows.
    scales: { x: { time: false, range: (u, lo, hi) => [0, Math.max(hi, run.duration || 1)] },
              N: {}, mm: {} },
    series: [
      { label: "t (s)", value: (u, v) => (v == null ? "–" : v.toFixed(3)) },
      { label: "force (N)", scale: "N", stroke: "#c2410c", width: 1.5,
        value: (u, v) => (v == null ? "–" : v.toFixed(1)) },
      { label: "position (mm)", scale: "mm", stroke: "#1d4ed8", width: 1.5,
        value: (u, v) => (v == null ? "–" : v.toFixed(3)) },
      { label: "command (mm)", scale: "mm", stroke: "#93a3c4", width: 1, dash: [5, 4],
        value: (u, v) => (v == null ? "–" : v.toFixed(3)) },
    ],
    axes: [
      { label: "time (s)" },
      { scale: "N", label: "force (N)", stroke: "#c2410c" },
      { scale: "mm", label: "position (mm)", side: 1, stroke: "#1d4ed8", grid: { show: false } },
    ],
  }, [[], [], [], []], timeEl);

  // uPlot's mode 2 takes (x, y) pairs that need not be sorted: the loop is one.
  const loopPlot = new uPlot({
    ...size(loopEl, 340),
    mode: 2,
    legend: { show: false },
    cursor: { show: false },
    scales: { x: { time: false }, y: {} },
    series: [
      {},
      { label: "previous cycle", stroke: "#c4b5fd", width: 1, paths: uPlot.paths.linear(),
        points: { show: false },
        facets: [{ scale: "x", auto: true }, { scale: "y", auto: true }] },
      { label: "current cycle", stroke: "#7c3aed", width: 1.5, paths: uPlot.paths.linear(),
        points: { show: false },
        facets: [{ scale: "x", auto: true }, { scale: "y", auto: true }] },
    ],
    axes: [{ scale: "x", label: "position (mm)" }, { scale: "y", label: "force (N)" }],
  }, [null, [[], []], [[], []]], loopEl);

  let dirty = false;
  function redraw() {
    dirty = false;
    timePlot.setData([run.t, run.F, run.x, run.xc]);
    loopPlot.setData([null, [loop.prevX, loop.prevF], [loop.x, loop.F]]);
    // People count cycles from 1; the file's cycle index counts from 0.
    $("loop-cycle").textContent = loop.cycle >= 0 ? loop.cycle + 1 + " (index " + loop.cycle + ")" : "–";
    live.draws++;
  }
  function schedule() {
    if (!dirty) { dirty = true; requestAnimationFrame(redraw); }
  }
  window.addEventListener("resize", () => {
    timePlot.setSize(size(timeEl, 340));
    loopPlot.setSize(size(loopEl, 340));
  });

  function newRun(r) {
    run.gen = r.run; run.id = r.id;
    run.duration = r.rate_hz > 0 ? r.planned / r.rate_hz : 0;
    run.t = []; run.F = []; run.x = []; run.xc = []; run.cycle = [];
    loop.cycle = -1; loop.x = []; loop.F = []; loop.prevX = []; loop.prevF = [];
    live.run = r;
    schedule();
  }

  function text(id, v) { const e = $(id); const s = String(v); if (e.textContent !== s) e.textContent = s; }

  function showStatus(s) {
    live.status = s;
    text("run-index", s.index || "–");
    text("run-count", s.of || "–");
    text("run-id", s.id || "–");
    text("dial-f", s.index ? s.dial_flexion : "–");
    text("dial-e", s.index ? s.dial_extension : "–");
    text("cadence", s.cadence || "–");
    text("period", s.cycle_period_s ? "(" + s.cycle_period_s.toFixed(4) + " s/cycle)" : "");
    text("cycle", s.cycle >= 0 ? s.cycle + 1 : s.index ? "hold" : "–");
    $("cycles-of").hidden = !(s.cycle >= 0);
    text("cycles", s.cycles || "–");
    text("samples", s.samples);
    text("planned", s.planned || "–");
    text("late", s.late);
    text("gaps", s.gaps);
    text("missed", s.missed);
    const il = $("interlock");
    text("interlock", s.interlock ? "TRIPPED" + (s.interlock_text ? ": " + s.interlock_text : "") : "clear");
    il.className = s.interlock ? "bad" : "ok";
    text("state", s.run_status ? s.state + " (" + s.run_status + ")" : s.state);
  }

  const es = new EventSource("events");
  const conn = $("conn");
  es.onopen = () => { conn.textContent = "live"; conn.className = "conn ok"; };
  es.onerror = () => { conn.textContent = "disconnected — retrying"; conn.className = "conn bad"; };
  es.addEventListener("hello", () => { live.events++; });
  es.addEventListener("end", () => {
    live.events++;
    live.ended = true;
    es.close(); // the daemon has finished: keep the last picture, do not retry
    conn.textContent = "daemon stopped";
    conn.className = "conn wait";
  });
  es.addEventListener("run", (e) => { live.events++; newRun(JSON.parse(e.data)); });
  es.addEventListener("status", (e) => {
    live.events++;
    live.statusEvents++;
    showStatus(JSON.parse(e.data));
  });
  es.addEventListener("dropped", (e) => {
    live.events++;
    const d = JSON.parse(e.data);
    live.dropped = d.total;
    text("dropped", d.total);
  });
  es.addEventListener("samples", (e) => {
    live.events++;
    const m = JSON.parse(e.data);
    if (m.run !== run.gen) return; // the tail of a run no longer shown
    const n = m.t.length;
    live.samplesReceived += n;
    for (let i = 0; i < n; i++) {
      const F = m.F[i], x = m.x[i] == null ? null : m.x[i] * 1e3;
      run.t.push(m.t[i]);
      run.F.push(F);
      run.x.push(x);
      run.xc.push(m.x_cmd[i] == null ? null : m.x_cmd[i] * 1e3);
      const c = m.cycle[i];
      run.cycle.push(c);
      if (c >= 0) {
        if (c !== loop.cycle) {
          if (loop.cycle >= 0) { loop.prevX = loop.x; loop.prevF = loop.F; }
          loop.cycle = c; loop.x = []; loop.F = [];
        }
        if (x != null && F != null) { loop.x.push(x); loop.F.push(F); }
      }
    }
    schedule();
  });

  // The live fit (kneebenchd(8), LIVE TRACKING): one coefficient of every cycle with its
  // +-2 standard errors, and the cycle's residual RMS, from /trend every 2 s.
  const trendEl = $("plot-trend"), coefSel = $("trend-coef");
  const trendPlot = new uPlot({
    ...size(trendEl, 260),
    scales: { x: { time: false }, c: {}, N: {} },
    series: [
      { label: "cycle" },
      { label: "coefficient", scale: "c", stroke: "#047857", width: 1.5 },
      { label: "-2 se", scale: "c", stroke: "#a7f3d0", width: 1 },
      { label: "+2 se", scale: "c", stroke: "#a7f3d0", width: 1 },
      { label: "rmse (N)", scale: "N", stroke: "#b91c1c", width: 1 },
    ],
    axes: [{ label: "cycle" }, { scale: "c", label: "coefficient" },
           { scale: "N", label: "rmse (N)", side: 1, grid: { show: false } }],
  }, [[], [], [], [], []], trendEl);
  live.trend = null;
  function drawTrend(doc) {
    live.trend = doc;
    const b = doc.blocks || [];
    if (b.length && !coefSel.options.length)
      for (const ph of Object.keys(b[0].coefficients))
        for (const q of ["c", "k", "f"]) coefSel.add(new Option(ph + "." + q, ph + "." + q));
    const [ph, q] = (coefSel.value || "stance_flexion.c").split(".");
    const cyc = [], v = [], lo = [], hi = [], r = [];
    for (const k of b) {
      const co = k.coefficients[ph] || {};
      cyc.push(k.last_cycle); v.push(co[q]); r.push(k.rmse_N);
      lo.push(co[q] == null ? null : co[q] - 2 * co["se_" + q]);
      hi.push(co[q] == null ? null : co[q] + 2 * co["se_" + q]);
    }
    trendPlot.setData([cyc, v, lo, hi, r]);
    text("trend-info", doc.run + ", " + b.length + " cycles, " + (doc.alarms || 0) + " CUSUM alarms" +
         (doc.ended ? ", " + doc.changes.length + " changes" : ""));
  }
  function pollTrend() {
    // (204 before any run was tracked: nothing yet)
    fetch("trend", { cache: "no-store" }).then((r) => (r.status === 200 ? r.json() : null))
      .then((d) => { if (d) drawTrend(d); }).catch(() => {}).finally(() => setTimeout(pollTrend, 2000));
  }
  coefSel.addEventListener("change", () => { if (live.trend) drawTrend(live.trend); });
  pollTrend();
})();

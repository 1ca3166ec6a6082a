// kneeplan report: the plan recomputed in the page at its own evaluations (report/explore.rs).
// The rules are those of planner/src/ranking.rs and planner/src/routine.rs: admission and
// score of each safe dose, then the daily routine's QP (solved here by a primal-dual interior
// point method) and its rounding to whole repetitions.
// The rules take the page's data and need no page: `kneeplanExplore(data).recompute(state)`
// (node loads this file the same way for debugging).
function kneeplanExplore(data) {
  "use strict";

  // ---- limits and assessment (limits.rs) ----
  function peak(ev, region, metric) {
    const r = ev.regions[region];
    if (!r || !(metric in r)) return undefined;
    const v = r[metric];
    return v === null ? NaN : v;
  }

  function applyChange(limits, change) {
    return limits.map((l) => {
      const c = Object.assign({}, l);
      for (const o of change.limits || []) {
        if ((o.region === "*" || o.region === l.region) && o.metric === l.metric) c.upper = o.upper;
      }
      return c;
    });
  }

  function assess(ev, limits, margin) {
    let worst = null;
    const ratios = [];
    for (const l of limits) {
      const lower = l.lower !== null && l.lower > 0 ? l.lower : null;
      if (l.upper === null && lower === null) continue;
      const p = peak(ev, l.region, l.metric);
      if (p === undefined) continue;
      const finite = Number.isFinite(p);
      const ratio = l.upper === null ? null : finite ? p / l.upper : Infinity;
      ratios.push({ region: l.region, metric: l.metric, ratio: ratio });
      if (ratio !== null && (worst === null || ratio > worst)) worst = ratio;
    }
    return { ratios: ratios, within: worst === null || worst <= 1 - margin };
  }

  // ---- stimulus (stimulus.rs) ----
  function cycleWeight(basis, ev, region) {
    const r = basis.reference[region];
    if (r === undefined) return null;
    const p = peak(ev, region, basis.metrics[region]);
    if (p === undefined || !Number.isFinite(p)) return null;
    return Math.pow(Math.max(p, 0) / r, basis.exponent);
  }

  // ---- ranking (ranking.rs) ----
  function rank(state, limits) {
    const g = data.goals;
    const targets = new Set(g.stimulate);
    const degenerated = new Set(g.degenerated);
    const out = [];
    for (const c of data.candidates) {
      if (!c.ranked) continue;
      const ev = data.evaluations[c.hash];
      if (!assess(ev, limits, data.ranking.safety_margin).within) continue;
      let s = 0;
      if (g.basis) {
        const w = Object.keys(g.basis.reference)
          .sort()
          .filter((t) => targets.has(t))
          .map((t) => cycleWeight(g.basis, ev, t))
          .filter((x) => x !== null);
        if (w.length) s = w.reduce((a, b) => a + b, 0) / w.length;
      }
      let risk = 0;
      for (const r of assess(ev, limits, 0).ratios) {
        const prot = !targets.has(r.region) || degenerated.has(r.region);
        if (prot && r.ratio !== null && r.ratio > risk) risk = r.ratio;
      }
      out.push({ exercise: c.exercise, stimulus: s, risk: risk, score: s - state.riskWeight * risk });
    }
    out.sort((a, b) => b.score - a.score || (a.exercise < b.exercise ? -1 : a.exercise > b.exercise ? 1 : 0));
    return out;
  }

  // ---- routine problem (routine.rs) ----
  function problem(state, limits) {
    const st = data.routine;
    const g = data.goals;
    const cands = data.candidates.filter((c) => c.in_routine);
    const allRegions = [];
    for (const l of limits) if (!allRegions.includes(l.region)) allRegions.push(l.region);
    const targets = g.basis
      ? Object.keys(g.basis.reference).sort().filter((t) => g.stimulate.includes(t) && allRegions.includes(t))
      : [];
    const regions = allRegions.filter((r) => limits.some((l) => l.region === r && l.upper !== null));
    const f = st.fatigue;
    const damage = regions.map(() => []);
    const stimulus = targets.map(() => []);
    const time = [];
    let floor = 0;
    cands.forEach((c, i) => {
      const ev = data.evaluations[c.hash];
      const a = assess(ev, limits, 0);
      regions.forEach((region, k) => {
        let rho = 0;
        for (const r of a.ratios) {
          if (r.region === region && f.metrics.includes(r.metric) && r.ratio !== null) rho = Math.max(rho, r.ratio);
        }
        const s = f.strength_fraction * Math.max(rho, 0);
        damage[k][i] = Math.pow(10, -(f.a - s) / f.b) / f.daily_allowance;
      });
      targets.forEach((t, k) => {
        const w = cycleWeight(g.basis, ev, t);
        stimulus[k][i] = w === null ? 0 : w;
      });
      time.push(ev.repetition_s);
      if (c.daily_activity && !st.activities_in_budget) floor += ev.repetition_s * c.min;
    });
    // strengthening.rs: exercises (not daily activities) at the group's least effort.
    const gs = st.strengthening;
    const trains = cands.map((c) => {
      const e = gs ? (data.evaluations[c.hash].efforts || {})[gs.group] : undefined;
      return gs && !c.daily_activity && e !== undefined && e >= gs.min_effort ? 1 : 0;
    });
    return {
      cands: cands,
      stimulus: stimulus,
      damage: damage,
      regions: regions,
      time: time,
      budget: 60 * state.budgetMin + floor,
      min: cands.map((c) => c.min),
      max: cands.map((c) => c.max),
      set: cands.map((c) => (c.daily_activity ? 1 : Math.min(Math.max(c.per_set, 1), Math.max(c.max, 1)))),
      K: g.basis ? g.basis.reference_cycles : 0,
      trains: trains,
      strengthMin: gs && trains.some((t) => t > 0) ? gs.min_repetitions : 0,
    };
  }

  const dot = (a, b) => a.reduce((s, x, i) => s + x * b[i], 0);

  function objective(p, n) {
    let total = 0;
    for (const s of p.stimulus) {
      const S = dot(s, n);
      total += p.K <= 0 ? S : S <= p.K ? S - (S * S) / (2 * p.K) : p.K / 2;
    }
    return total;
  }

  function bounds(p) {
    return p.damage.map((d) => dot(d, p.min) + 1);
  }

  const REL = 1e-9;
  function within(p, n, b) {
    return meets(p, n, b, p.strengthMin);
  }

  function meets(p, n, b, r) {
    for (let k = 0; k < p.damage.length; k++) if (dot(p.damage[k], n) > b[k] * (1 + REL)) return false;
    if (dot(p.time, n) > p.budget * (1 + REL)) return false;
    if (dot(p.trains, n) < r * (1 - REL)) return false;
    return n.every((x, i) => x >= p.min[i] - REL && x <= p.max[i] + REL);
  }

  // min ½xᵀPx + qᵀx  s.t. Ax ≤ b: Mehrotra's predictor-corrector on the normal equations.
  function qp(P, q, A, b) {
    const n = q.length;
    const m = b.length;
    let x = new Array(n).fill(0);
    let s = b.map((bi, i) => Math.max(bi - dot(A[i], x), 1));
    let z = new Array(m).fill(1);
    const norm = (v) => v.reduce((a, y) => Math.max(a, Math.abs(y)), 0);
    const scaleB = 1 + norm(b);
    const scaleQ = 1 + norm(q);
    for (let it = 0; it < 200; it++) {
      const Px = P.map((row) => dot(row, x));
      const rd = q.map((qi, j) => qi + Px[j] + A.reduce((acc, row, i) => acc + row[j] * z[i], 0));
      const rp = A.map((row, i) => dot(row, x) + s[i] - b[i]);
      const mu = dot(s, z) / m;
      if (norm(rd) / scaleQ < 1e-11 && norm(rp) / scaleB < 1e-11 && mu < 1e-12 * scaleB) break;
      const w = s.map((si, i) => z[i] / si);
      const H = P.map((row) => row.slice());
      for (let i = 0; i < m; i++) {
        const a = A[i];
        for (let j = 0; j < n; j++) {
          if (a[j] === 0) continue;
          for (let k = 0; k < n; k++) H[j][k] += a[j] * w[i] * a[k];
        }
      }
      for (let j = 0; j < n; j++) H[j][j] += 1e-13 * (1 + Math.abs(H[j][j]));
      const L = cholesky(H);
      const solve = (rc) => {
        const t = rp.map((r, i) => w[i] * r + rc[i] / s[i]);
        const rhs = rd.map((r, j) => -r - A.reduce((acc, row, i) => acc + row[j] * t[i], 0));
        const dx = cholSolve(L, rhs);
        const ds = A.map((row, i) => -rp[i] - dot(row, dx));
        const dz = ds.map((d, i) => (rc[i] - z[i] * d) / s[i]);
        return { dx: dx, ds: ds, dz: dz };
      };
      const step = (d) => {
        let a = 1;
        for (let i = 0; i < m; i++) {
          if (d.ds[i] < 0) a = Math.min(a, -s[i] / d.ds[i]);
          if (d.dz[i] < 0) a = Math.min(a, -z[i] / d.dz[i]);
        }
        return a;
      };
      const aff = solve(s.map((si, i) => -si * z[i]));
      const aa = step(aff);
      const muAff = s.reduce((acc, si, i) => acc + (si + aa * aff.ds[i]) * (z[i] + aa * aff.dz[i]), 0) / m;
      const sigma = Math.pow(muAff / mu, 3);
      const d = solve(s.map((si, i) => -si * z[i] - aff.ds[i] * aff.dz[i] + sigma * mu));
      const alpha = Math.min(1, 0.99 * step(d));
      x = x.map((xi, j) => xi + alpha * d.dx[j]);
      s = s.map((si, i) => si + alpha * d.ds[i]);
      z = z.map((zi, i) => zi + alpha * d.dz[i]);
    }
    return x;
  }

  function cholesky(H) {
    const n = H.length;
    const L = H.map(() => new Array(n).fill(0));
    for (let j = 0; j < n; j++) {
      let d = H[j][j];
      for (let k = 0; k < j; k++) d -= L[j][k] * L[j][k];
      L[j][j] = Math.sqrt(Math.max(d, 1e-300));
      for (let i = j + 1; i < n; i++) {
        let v = H[i][j];
        for (let k = 0; k < j; k++) v -= L[i][k] * L[j][k];
        L[i][j] = v / L[j][j];
      }
    }
    return L;
  }

  function cholSolve(L, r) {
    const n = L.length;
    const y = new Array(n).fill(0);
    for (let i = 0; i < n; i++) {
      let v = r[i];
      for (let k = 0; k < i; k++) v -= L[i][k] * y[k];
      y[i] = v / L[i][i];
    }
    const x = new Array(n).fill(0);
    for (let i = n - 1; i >= 0; i--) {
      let v = y[i];
      for (let k = i + 1; k < n; k++) v -= L[k][i] * x[k];
      x[i] = v / L[i][i];
    }
    return x;
  }

  function relaxed(p) {
    const n = p.min.length;
    const K = p.K;
    const nz = K > 0 ? p.stimulus.length : 0;
    const nv = n + nz;
    const P = Array.from({ length: nv }, () => new Array(nv).fill(0));
    const q = new Array(nv).fill(0);
    p.time.forEach((t, i) => (q[i] = (data.routine.time_weight_per_min * t) / 60));
    const A = [];
    const b = [];
    const row = (entries) => {
      const r = new Array(nv).fill(0);
      for (const [j, v] of entries) r[j] += v;
      return r;
    };
    p.stimulus.forEach((s, t) => {
      if (nz > 0) {
        P[n + t][n + t] = 1 / (K * K);
        q[n + t] = -1 / K;
        const r = row([[n + t, 1]]);
        for (let i = 0; i < n; i++) r[i] = -s[i];
        A.push(r);
        b.push(0);
        A.push(row([[n + t, 1]]));
        b.push(K);
      } else {
        for (let i = 0; i < n; i++) q[i] -= s[i];
      }
    });
    const bd = bounds(p);
    p.damage.forEach((d, k) => {
      const r = new Array(nv).fill(0);
      d.forEach((v, i) => (r[i] = v));
      A.push(r);
      b.push(bd[k]);
    });
    const tr = new Array(nv).fill(0);
    p.time.forEach((t, i) => (tr[i] = t / 60));
    A.push(tr);
    b.push(p.budget / 60);
    if (p.strengthMin > 0) {
      const sr = new Array(nv).fill(0);
      p.trains.forEach((t, i) => (sr[i] = -t));
      A.push(sr);
      b.push(-p.strengthMin);
    }
    for (let i = 0; i < n; i++) {
      A.push(row([[i, 1]]));
      b.push(p.max[i]);
      A.push(row([[i, -1]]));
      b.push(-p.min[i]);
    }
    return qp(P, q, A, b).slice(0, n);
  }

  function round(p, x) {
    const n = x.map((xi, i) => {
      const v = Math.min(Math.max(Math.floor(xi + 1e-6), Math.ceil(p.min[i])), Math.floor(p.max[i]));
      return v < p.set[i] && p.min[i] <= 0 ? 0 : v;
    });
    const b = bounds(p);
    meetStrength(p, n, x, b);
    if (!within(p, n, b)) {
      throw new Error(dot(p.trains, n) < p.strengthMin * (1 - REL)
        ? "no whole repetitions meet the strengthening minimum of " + p.strengthMin + " within the other constraints"
        : "rounding down gives no feasible routine");
    }
    const cap = p.max.reduce((a, v) => a + v, 0) + 1;
    let steps = 0;
    for (;;) {
      const f0 = objective(p, n);
      let best = null;
      for (let i = 0; i < n.length; i++) {
        const step = n[i] === 0 ? Math.max(p.set[i], 1) : 1;
        if (n[i] + step > p.max[i]) continue;
        n[i] += step;
        const gain = (objective(p, n) - f0) / step;
        if (gain > 1e-12 && within(p, n, b) && (best === null || gain > best.gain)) best = { i: i, step: step, gain: gain };
        n[i] -= step;
      }
      if (best === null || steps >= cap) break;
      n[best.i] += best.step;
      steps += 1;
    }
    for (let i = 0; i < n.length; i++) {
      while (n[i] > Math.ceil(p.min[i])) {
        const f0 = objective(p, n);
        const before = n[i];
        n[i] = n[i] - 1 < p.set[i] && p.min[i] <= 0 ? 0 : n[i] - 1;
        if (objective(p, n) < f0 - 1e-12 || !within(p, n, b)) {
          n[i] = before;
          break;
        }
      }
    }
    return n;
  }

  // routine.rs meet_strength: the trainers by relaxed value, raised while the rest holds.
  function meetStrength(p, n, x, b) {
    const order = n.map((_, i) => i).filter((i) => p.trains[i] > 0);
    order.sort((a, c) => x[c] - x[a] || a - c);
    const short = () => dot(p.trains, n) < p.strengthMin * (1 - REL);
    for (const i of order) {
      while (short()) {
        const step = n[i] === 0 ? Math.max(p.set[i], 1) : 1;
        if (n[i] + step > p.max[i]) break;
        n[i] += step;
        if (!meets(p, n, b, 0)) {
          n[i] -= step;
          break;
        }
      }
    }
  }

  // routine.rs compose: a strengthening minimum that leaves no routine is dropped.
  function solve(p) {
    const x = relaxed(p);
    // The interior point method does not certify infeasibility: a relaxed optimum short of
    // the minimum is taken as Clarabel's infeasible status.
    if (p.strengthMin > 0 && dot(p.trains, x) < p.strengthMin * (1 - 1e-6)) {
      throw new Error("the strengthening minimum is infeasible");
    }
    return round(p, x);
  }

  function recompute(state) {
    const limits = applyChange(data.limits, state.change);
    const ranking = rank(state, limits);
    const p = problem(state, limits);
    let routine = [];
    let note = "";
    try {
      let n;
      try {
        n = solve(p);
      } catch (e) {
        if (!(p.strengthMin > 0)) throw e;
        p.strengthMin = 0;
        n = solve(p);
      }
      routine = p.cands
        .map((c, i) => ({ exercise: c.exercise, repetitions: n[i], daily_activity: c.daily_activity, minutes: (n[i] * p.time[i]) / 60, per_set: c.per_set }))
        .filter((r) => r.repetitions > 0 || r.daily_activity);
    } catch (e) {
      note = String(e.message || e);
    }
    return { ranking: ranking, routine: routine, note: note };
  }

  function same(result, expected) {
    const rk = result.ranking.map((r) => r.exercise).join(",") === expected.ranking.join(",");
    const want = {};
    for (const r of expected.routine) want[r.exercise] = r.repetitions;
    const got = {};
    for (const r of result.routine) got[r.exercise] = r.repetitions;
    const keys = new Set(Object.keys(want).concat(Object.keys(got)));
    let rt = true;
    for (const k of keys) if ((want[k] || 0) !== (got[k] || 0)) rt = false;
    return rk && rt;
  }

  return { recompute: recompute, same: same, problem: problem, relaxed: relaxed, round: round, applyChange: applyChange };
}

if (typeof module !== "undefined") module.exports = kneeplanExplore;

if (typeof document !== "undefined") (function () {
  "use strict";
  const data = JSON.parse(document.getElementById("kp-data").textContent);
  const status = document.getElementById("kp-status");
  const errors = [];
  window.addEventListener("error", (e) => {
    errors.push(String(e.message));
    status.dataset.errors = String(errors.length);
    status.textContent = "script error: " + errors.join("; ");
  });
  const kp = kneeplanExplore(data);
  const recompute = kp.recompute;
  const same = kp.same;

  // ---- the page ----
  const el = (id) => document.getElementById(id);
  const region = el("kp-region");
  const metric = el("kp-metric");
  const upper = el("kp-upper");
  const risk = el("kp-risk-weight");
  const budget = el("kp-budget");

  // The upper limit applies only once the reader has changed it: untouched, every region
  // keeps its own limit (a lesion's lowered one included).
  let edited = false;
  function stateOfControls() {
    const change = { limits: [] };
    const u = parseFloat(upper.value);
    if (edited && upper.value !== "" && Number.isFinite(u) && u > 0) change.limits.push({ region: region.value, metric: metric.value, upper: u });
    return { change: change, riskWeight: parseFloat(risk.value), budgetMin: parseFloat(budget.value) };
  }

  function currentUpper() {
    const l = data.limits.find((x) => x.metric === metric.value && (region.value === "*" || x.region === region.value));
    return l && l.upper !== null ? l.upper : "";
  }

  function render(result) {
    const ol = el("kp-ranking");
    ol.innerHTML = "";
    for (const r of result.ranking) {
      const li = document.createElement("li");
      li.dataset.exercise = r.exercise;
      li.textContent = r.exercise.replace(/_/g, " ") + " — score " + r.score.toFixed(3) + " (stimulus " + r.stimulus.toFixed(3) + ", risk " + r.risk.toFixed(3) + ")";
      ol.appendChild(li);
    }
    if (!result.ranking.length) ol.innerHTML = "<li>no exercise is admitted under these limits</li>";
    const tb = el("kp-routine");
    tb.innerHTML = "";
    for (const r of result.routine) {
      const tr = document.createElement("tr");
      tr.dataset.exercise = r.exercise;
      tr.dataset.repetitions = String(r.repetitions);
      const per = Math.max(1, Math.round(r.per_set));
      const rest = r.repetitions % per;
      const sets = r.daily_activity ? "daily activity" : Math.floor(r.repetitions / per) + " × " + per + (rest ? " + " + rest : "");
      for (const v of [r.exercise.replace(/_/g, " "), sets, String(r.repetitions), r.minutes.toFixed(1)]) {
        const td = document.createElement("td");
        td.textContent = v;
        tr.appendChild(td);
      }
      tb.appendChild(tr);
    }
    el("kp-routine-note").textContent = result.note ? "no routine: " + result.note : "";
  }

  function update() {
    render(recompute(stateOfControls()));
  }

  // Every case kneeplan computed (the plan as it is, and changed limits) is recomputed here.
  function selfCheck() {
    let agree = 0;
    const disagree = [];
    for (const c of data.cases) {
      const r = recompute({ change: c.change, riskWeight: c.risk_weight, budgetMin: c.budget_min });
      if (same(r, c)) agree += 1;
      else disagree.push(c.name);
    }
    status.dataset.agree = String(agree);
    status.dataset.cases = String(data.cases.length);
    status.dataset.disagree = disagree.join(",");
    return disagree;
  }

  for (const c of [region, metric]) c.addEventListener("change", () => { edited = false; upper.value = currentUpper(); update(); });
  upper.addEventListener("input", () => { edited = true; update(); });
  for (const c of [risk, budget]) c.addEventListener("input", update);
  el("kp-reset").addEventListener("click", () => {
    edited = false;
    risk.value = data.ranking.risk_weight;
    budget.value = data.goals.time_budget_min;
    upper.value = currentUpper();
    update();
  });

  // `#case=K` sets the controls to kneeplan's case K (the browser test's entry).
  function fromHash() {
    const m = /case=(\d+)/.exec(location.hash);
    if (!m) return;
    const c = data.cases[parseInt(m[1], 10)];
    if (!c) return;
    const o = (c.change.limits || [])[0];
    if (o) {
      region.value = o.region;
      metric.value = o.metric;
      region.dispatchEvent(new Event("change"));
      upper.value = String(o.upper);
      upper.dispatchEvent(new Event("input"));
    }
    risk.value = String(c.risk_weight);
    risk.dispatchEvent(new Event("input"));
    budget.value = String(c.budget_min);
    budget.dispatchEvent(new Event("input"));
    status.dataset.case = m[1];
  }

  upper.value = currentUpper();
  update();
  const disagree = selfCheck();
  fromHash();
  if (!errors.length) {
    status.dataset.ok = disagree.length ? "0" : "1";
    status.textContent = disagree.length
      ? "The page's recomputation differs from kneeplan's in: " + disagree.join(", ")
      : "The page's recomputation agrees with kneeplan on all " + data.cases.length + " cases it was given.";
  }
})();

// The graspd dashboard: cameras, device panels and jogs, grasps with their progress and
// plots, the E-stop, the simulator's switches and the event log, over the daemon's API.

import { Api, ApiError, Socket, mergePatch } from "./api.js";
import { initPlace, renderPlace } from "./place.js";
import { Plots } from "./plots.js";

const $ = (sel, root = document) => root.querySelector(sel);
const $$ = (sel, root = document) => [...root.querySelectorAll(sel)];
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

const RATE_HZ = 10; // state updates a second
const HOLD_DELAY_MS = 350; // a press longer than this keeps jogging until released
const LOG_MAX = 400;
const STEPS = {
  deg: [0.1, 0.5, 1, 5, 10],
  "mm-stand": [0.1, 1, 5, 20, 50],
  "mm-arm": [1, 5, 10, 25, 50],
};
const DEFAULT_STEP = { deg: 1, "mm-stand": 5, "mm-arm": 10 };
// The simulator's fault switches and their modes, by device, as GET sim/faults lists them.
let faultModes = {};
const QUIET = new Set(["ready>moving", "moving>ready"]); // motion itself: not logged

const api = new Api();
let rig = null; // the daemon's state (GET state, then telemetry's merge patches)
let config = null;
let grasp = null; // the grasp on show: {id, method, state, outcome, reason, reps, ...}
let tolerance = 1.0;
let plots = null;
let renderQueued = false;
let unseenFaults = 0;
const seenEvents = new Set();
const steps = {};

// -- small helpers ------------------------------------------------------------------------

function fmt(v, digits = 1) {
  return typeof v === "number" && Number.isFinite(v) ? v.toFixed(digits) : "—";
}

function clock(t) {
  const d = t ? new Date(t * 1000) : new Date();
  return d.toLocaleTimeString("en-GB", { hour12: false });
}

function toast(text, level = "info", ms = 4000) {
  const el = document.createElement("div");
  el.className = `toast ${level}`;
  el.textContent = text;
  $("#toasts").prepend(el);
  while ($("#toasts").children.length > 4) $("#toasts").lastChild.remove();
  setTimeout(() => el.remove(), ms);
}

function describe(err) {
  if (err instanceof ApiError) return err.status ? `${err.status} ${err.code}: ${err.message}` : err.message;
  return String(err);
}

function report(what, err) {
  if (err instanceof ApiError && err.status === 401) return; // the login dialog says it
  toast(`${what}: ${describe(err)}`, "error", 6000);
  log("warn", "operator", `${what} refused: ${describe(err)}`);
}

async function act(what, fn, { quiet = false } = {}) {
  try {
    const result = await fn();
    if (!quiet) log("info", "operator", what);
    return result;
  } catch (err) {
    report(what, err);
    return undefined;
  }
}

// -- the event log ----------------------------------------------------------------------------

function log(level, src, msg, t) {
  const li = document.createElement("li");
  li.className = level;
  li.innerHTML = "<time></time><span class=src></span><span class=msg></span>";
  li.children[0].textContent = clock(t);
  li.children[1].textContent = src;
  li.children[1].title = src;
  li.children[2].textContent = msg;
  const list = $("#log");
  list.prepend(li);
  while (list.children.length > LOG_MAX) list.lastChild.remove();
  const logShown = $('[data-panel="log"]').classList.contains("active");
  if (level === "error" && !logShown) {
    unseenFaults += 1;
    $("#log-badge").textContent = String(unseenFaults);
    $("#log-badge").classList.remove("hidden");
  }
}

function deviceEvent(e, fromSnapshot = false) {
  if (QUIET.has(`${e.previous}>${e.state}`)) return;
  // A snapshot after a reconnect repeats events already logged.
  const key = `${e.time}|${e.device}|${e.state}`;
  if (seenEvents.has(key)) return;
  seenEvents.add(key);
  if (seenEvents.size > 2000) seenEvents.delete(seenEvents.values().next().value);
  if (e.state === "faulted") {
    // Live faults come as notify_fault too; the snapshot's are logged from here.
    if (fromSnapshot) log("error", e.device, `FAULT: ${e.fault || "faulted"}`, e.time);
    return;
  }
  const level = e.previous === "faulted" && e.state !== "disconnected" ? "good" : "info";
  log(level, e.device, `${e.previous} → ${e.state}`, e.time);
}

// -- state and rendering --------------------------------------------------------------------

function queueRender() {
  if (renderQueued) return;
  renderQueued = true;
  requestAnimationFrame(() => {
    renderQueued = false;
    render();
  });
}

function pill(el, cls, text) {
  el.className = `pill ${cls}`;
  el.textContent = text;
}

function render() {
  if (!rig) return;
  const devices = rig.devices || {};
  const estop = rig.estop || {};
  const control = rig.control || {};
  $("#mode").classList.toggle("hidden", !rig.simulated);
  $("#sim-tab").classList.toggle("hidden", !rig.simulated);
  for (const el of document.querySelectorAll(".sim-only")) el.hidden = !rig.simulated;

  const homing = control.homing || Object.values(devices).some((d) => d.state === "homing");
  if (estop.latched) pill($("#readiness"), "bad", "E-STOP LATCHED");
  else if (rig.ready) pill($("#readiness"), "ok", "READY");
  else if (homing) pill($("#readiness"), "warn", "HOMING");
  else pill($("#readiness"), "warn", "NOT READY");
  $("#estop").classList.toggle("latched", !!estop.latched);
  const faulted = Object.values(devices).filter((d) => d.fault);
  $("#reset").classList.toggle("attention", !!estop.latched || faulted.length > 0);

  renderChips(devices);
  renderOverview(devices);
  ensurePanels(devices);
  const jaws = devices.arm?.info?.jaw_range_mm;
  const width = $("#jaw-width");
  if (jaws && width) [width.min, width.max] = jaws.map(String); // the device's own range
  for (const [name, d] of Object.entries(devices)) if (d.kind !== "camera") renderDevice(name, d);
  for (const side of ["left", "right"]) renderCamera(side, devices[`camera_${side}`]);

  const verg = $("#vergence");
  const on = control.vergence;
  verg.setAttribute("aria-pressed", on === true ? "true" : "false");
  verg.querySelector("b").textContent =
    on === null || on === undefined ? "n/a" : control.vergence_held ? "held" : on ? "on" : "off";

  const running = control.grasp || null;
  $("#grasp-start").disabled = running !== null || !!estop.latched;
  $("#grasp-cancel").disabled = running === null;
  renderPlace(control, estop);
  renderBanner();
}

function renderChips(devices) {
  const chips = $("#chips");
  for (const [name, d] of Object.entries(devices)) {
    let chip = chips.querySelector(`[data-device="${name}"]`);
    if (!chip) {
      chip = document.createElement("span");
      chip.dataset.device = name;
      chip.innerHTML = "<i></i><span></span>";
      chip.querySelector("span").textContent = name.replace("camera_", "cam_");
      chip.addEventListener("click", () => selectTab("devices", name));
      chips.append(chip);
    }
    chip.className = `chip ${d.state}`;
    chip.title = `${name}: ${d.state}${d.fault ? ` (${d.fault})` : ""}`;
  }
}

function where(d) {
  const p = d.position || {};
  if (d.kind === "ptu") return `pan ${fmt(p.pan_deg, 2)}° tilt ${fmt(p.tilt_deg, 2)}°`;
  if (d.kind === "stand") return `L ${fmt(p.left_mm)} R ${fmt(p.right_mm)} H ${fmt(p.height_mm)} mm`;
  if (d.kind === "arm") return `${fmt(p.x_mm)}, ${fmt(p.y_mm)}, ${fmt(p.z_mm)} mm · jaws ${fmt(p.jaw_mm)}`;
  if (d.kind === "camera") return `${fmt(d.frames?.fps, 1)} fps · frame ${d.frames?.seq ?? "—"}`;
  return "";
}

function renderOverview(devices) {
  const body = $("#overview");
  for (const [name, d] of Object.entries(devices)) {
    let row = body.querySelector(`[data-device="${name}"]`);
    if (!row) {
      row = document.createElement("tr");
      row.dataset.device = name;
      row.innerHTML = "<td></td><td><i></i><span></span></td><td></td><td></td>";
      row.children[0].textContent = name;
      row.addEventListener("click", () => selectTab("devices", name));
      body.append(row);
    }
    row.className = d.state;
    row.children[1].querySelector("span").textContent = d.state;
    row.children[2].textContent = where(d);
    const fault = d.fault || (d.last_fault ? `last: ${d.last_fault.message}` : "—");
    row.children[3].textContent = fault;
    row.children[3].title = fault;
  }
}

// -- device panels, built from the state -------------------------------------------------------

const panelNames = [];

function panelLabel(name, d) {
  if (d.kind === "ptu") return `PTU ${name.replace(/^ptu_/, "").replace(/_/g, " ")}`;
  if (d.kind === "stand" || d.kind === "arm") return d.kind[0].toUpperCase() + d.kind.slice(1);
  return name.replace(/_/g, " ");
}

/** One panel and tab per moving device in the state, from its kind's template. */
function ensurePanels(devices) {
  const card = $("#device-tabs").closest(".card");
  const simPanel = card.querySelector(':scope > .tab-panel[data-panel="sim"]');
  for (const [name, d] of Object.entries(devices)) {
    if (d.kind === "camera" || panelNames.includes(name)) continue;
    const template = $(`#panel-${d.kind}`) || $("#panel-generic");
    const panel = template.content.firstElementChild.cloneNode(true);
    panel.dataset.panel = name;
    panel.dataset.device = name;
    for (const el of panel.querySelectorAll("[data-ptu]")) el.dataset.ptu = name.replace(/^ptu_/, "");
    const generic = panel.querySelector(".readout.generic");
    if (generic) {
      for (const key of Object.keys(d.position || {})) {
        const cell = document.createElement("div");
        const small = document.createElement("small");
        small.textContent = key;
        const b = document.createElement("b");
        b.dataset.pos = key;
        b.textContent = "—";
        cell.append(small, b);
        generic.append(cell);
      }
    }
    card.insertBefore(panel, simPanel);
    const tab = document.createElement("button");
    tab.type = "button";
    tab.setAttribute("role", "tab");
    tab.dataset.tab = name;
    tab.innerHTML = '<i class="dot"></i>';
    tab.append(panelLabel(name, d));
    tab.addEventListener("click", () => selectTab("devices", name));
    $("#device-tabs").insertBefore(tab, $("#sim-tab"));
    buildSteps(panel);
    bindJogs(panel);
    if (d.kind === "arm") bindJaws(panel);
    panelNames.push(name);
    if (panelNames.length === 1) selectTab("devices", name);
  }
}

function renderDevice(name, d) {
  const panel = $(`[data-panel="${name}"]`);
  const tab = $(`#device-tabs [data-tab="${name}"] .dot`);
  if (!panel) return;
  if (!d) {
    panel.querySelector(".dev-state").innerHTML = '<span class="pill off">not on this rig</span>';
    return;
  }
  tab.className = `dot ${d.state}`;
  const cls = { ready: "ok", moving: "ok", faulted: "bad" }[d.state] || "warn";
  panel.querySelector(".dev-state").innerHTML =
    `<span class="pill ${cls}">${d.state}</span>` +
    `<span class="pill ${d.connected ? "ok" : "bad"}">${d.connected ? "connected" : "disconnected"}</span>` +
    `<span class="pill ${d.homed ? "ok" : "warn"}">${d.homed ? "homed" : "not homed"}</span>`;
  const pos = d.position || {};
  for (const el of panel.querySelectorAll("[data-pos]")) {
    const v = pos[el.dataset.pos];
    el.textContent = fmt(v, el.dataset.pos.endsWith("_deg") ? 2 : 1);
  }
  const faultBox = panel.querySelector(".dev-fault");
  faultBox.replaceChildren();
  if (d.fault) {
    const div = document.createElement("div");
    div.className = "fault";
    div.textContent = `Fault: ${d.fault}`;
    faultBox.append(div);
  } else if (d.last_fault) {
    const div = document.createElement("div");
    div.className = "last";
    div.textContent = `Last fault ${clock(d.last_fault.time)}: ${d.last_fault.message}`;
    faultBox.append(div);
  } else {
    faultBox.innerHTML = '<div class="last">No faults.</div>';
  }
}

function renderCamera(side, d) {
  const fig = $(`.cam[data-side="${side}"]`);
  const info = $(`#cam-${side}-info`);
  if (!d) {
    info.textContent = "not on this rig";
    return;
  }
  const f = d.frames || {};
  info.textContent = `${d.state} · ${fmt(f.fps, 1)} fps · #${f.seq ?? "—"}`;
  fig.classList.toggle("faulted", !!d.fault);
  if (d.fault) $(`#cam-${side}-msg`).textContent = `FAULT: ${d.fault}`;
}

let pendingBanner = null; // set by a refused token until the operator logs in again

function renderBanner() {
  const banner = $("#banner");
  const text = $("#banner-text");
  const action = $("#banner-action");
  const estop = rig?.estop || {};
  const faulted = Object.values(rig?.devices || {}).filter((d) => d.fault && !estop.latched);
  let kind = null;
  if (estop.latched) {
    kind = "bad";
    text.textContent = `EMERGENCY STOP LATCHED${estop.reason ? ` — ${estop.reason}` : ""}${estop.time ? ` (${clock(estop.time)})` : ""}. Every device is halted until Reset.`;
    action.textContent = "Reset";
    action.onclick = doReset;
  } else if (pendingBanner) {
    kind = "bad";
    text.textContent = pendingBanner;
    action.textContent = "Log in";
    action.onclick = () => openLogin();
  } else if (faulted.length) {
    kind = "warn";
    text.textContent = faulted.map((d) => `${d.name} faulted: ${d.fault}`).join(" · ");
    action.textContent = "Reset";
    action.onclick = doReset;
  }
  banner.className = `banner ${kind === "warn" ? "warn" : ""} ${kind === null ? "hidden" : ""}`;
}

// -- grasps ---------------------------------------------------------------------------------

function graspFor(id) {
  if (!grasp || grasp.id !== id) {
    grasp = { id, method: null, state: "running", outcome: null, reason: null, reps: [], started: null, ended: null, ballistic: null };
  }
  return grasp;
}

function applyRecord(rec) {
  if (!rec) return;
  const g = graspFor(rec.id);
  g.state = rec.state;
  g.outcome = rec.outcome;
  g.reason = rec.reason;
  g.started = rec.started;
  g.ended = rec.ended;
  g.final_error_mm = rec.final_error_mm;
  if (Array.isArray(rec.repetitions)) g.reps = rec.repetitions.slice();
}

function renderGrasp() {
  const g = grasp;
  const reps = g ? g.reps.filter(Boolean) : [];
  $("#grasp-id").textContent = g ? g.id : "—";
  $("#grasp-method").textContent = g && g.method ? `· ${g.method}` : "";
  $("#grasp-reps").textContent = String(reps.length);
  const last = reps[reps.length - 1];
  const err = g && g.outcome && g.final_error_mm ? g.final_error_mm : last ? last.error_mm : null;
  $$("#grasp-axes .axis").forEach((row, k) => {
    const v = err ? err[k] : null;
    row.querySelector(".val").textContent = v === null || v === undefined ? "—" : `${v >= 0 ? "+" : ""}${v.toFixed(2)} mm`;
    const mag = v === null || v === undefined ? 0 : Math.min(100, (Math.log10(1 + Math.abs(v)) / 2) * 100);
    row.querySelector(".bar i").style.width = `${mag}%`;
    row.classList.toggle("within", v !== null && v !== undefined && Math.abs(v) <= tolerance);
  });
  const badge = $("#grasp-outcome");
  const reason = $("#grasp-reason");
  if (!g) {
    badge.className = "outcome idle";
    badge.textContent = "idle";
    reason.className = "reason muted";
    reason.textContent = `Distance to the reference point per axis (tolerance ±${tolerance} mm)`;
  } else if (g.outcome) {
    badge.className = `outcome ${g.outcome}`;
    badge.textContent = g.outcome.replace("_", " ");
    reason.textContent = g.reason || "";
    reason.className = `reason ${g.outcome === "succeeded" ? "good" : "bad"}`;
  } else {
    badge.className = "outcome running";
    badge.textContent = g.ballistic ? "ballistic" : "approach";
    reason.className = "reason muted";
    reason.textContent = g.ballistic
      ? `Ballistic grasp: jaws to ${fmt(g.ballistic.opening_mm)} mm` +
        (g.ballistic.size_mm ? ` (object ≈ ${fmt(g.ballistic.size_mm)} mm)` : "")
      : `Approaching the reference point (tolerance ±${tolerance} mm per axis)`;
  }
  const summary = plots ? plots.show(g) : { points: 0, meanPeriodMs: null };
  $("#plot-approach").dataset.points = String(summary.points);
  $("#plot-timing").dataset.points = String(summary.points);
  $("#timing-summary").textContent =
    summary.meanPeriodMs ? `⌀ ${fmt(summary.meanPeriodMs, 0)} ms · ${fmt(1000 / summary.meanPeriodMs, 1)} Hz` : "";
}

async function reconcile(id) {
  try {
    applyRecord(await api.get(`grasp/${encodeURIComponent(id)}`));
  } catch (err) {
    if (!(err instanceof ApiError && err.status === 404)) report("Reading the grasp", err);
  }
}

async function onGraspNote(method, p) {
  if (method === "notify_grasp_started") {
    const g = graspFor(p.id);
    g.method = p.method;
    g.started = p.time;
    log("info", "grasp", `grasp ${p.id} started (${p.method})`, p.time);
  } else if (method === "notify_grasp_repetition") {
    const g = graspFor(p.id);
    g.reps[p.repetition - 1] = p;
  } else if (method === "notify_grasp_ballistic") {
    const g = p.id ? graspFor(p.id) : grasp;
    if (g) g.ballistic = p;
  } else if (method === "notify_grasp_outcome") {
    const g = graspFor(p.id);
    // The record holds every repetition: it replaces what the notifications brought.
    await reconcile(p.id);
    g.outcome = p.outcome;
    g.reason = p.reason;
    g.state = "done";
    const level = p.outcome === "succeeded" ? "good" : p.outcome === "cancelled" ? "warn" : "error";
    log(level, "grasp", `grasp ${p.id} ${p.outcome} after ${p.repetitions} repetitions: ${p.reason || ""}`, p.ended || p.time);
  }
  renderGrasp();
}

// -- telemetry ------------------------------------------------------------------------------

function onNotify(method, p) {
  if (method === "notify_snapshot") {
    if (p.topic === "state") {
      rig = p.data;
      queueRender();
    } else if (p.topic === "grasp") {
      if (p.data) {
        const keep = grasp && grasp.id === p.data.id ? grasp.method : null;
        applyRecord(p.data);
        grasp.method = grasp.method || keep;
      }
      renderGrasp();
    } else if (p.topic === "events") {
      for (const e of p.data || []) deviceEvent(e, true);
    }
  } else if (method === "notify_state_update") {
    if (rig) {
      mergePatch(rig, p.changes);
      queueRender();
    }
  } else if (method === "notify_device_state") {
    deviceEvent(p);
  } else if (method === "notify_fault") {
    log("error", p.device, `FAULT: ${p.message || "faulted"}`, p.time);
  } else if (method.startsWith("notify_grasp_")) {
    onGraspNote(method, p);
  }
}

let linkUp = false;
let linkLost = false;

function onLink(status) {
  const el = $("#link");
  if (status === "live") pill(el, "ok", `live · ${RATE_HZ} Hz`);
  else if (status === "live-read") pill(el, "ok", "live · read-only");
  else if (status === "connecting") pill(el, "warn", "connecting…");
  else pill(el, "bad", "offline");
  const up = status.startsWith("live");
  if (linkUp && status === "offline") {
    log("warn", "dashboard", "telemetry lost; reconnecting");
    linkLost = true;
  }
  if (up && linkLost) {
    log("good", "dashboard", "telemetry back");
    linkLost = false;
  }
  if (up || status === "offline") linkUp = up;
}

const socket = new Socket(api, {
  onNotify,
  onStatus: onLink,
  onOpen: () => {
    socket.call("subscribe", { topics: ["state", "grasp", "events"], rate_hz: RATE_HZ }).catch((e) => report("Subscribing", e));
    startStreams();
  },
});

// -- cameras ----------------------------------------------------------------------------------

const streamRetry = {};

async function startStream(side) {
  clearTimeout(streamRetry[side]);
  const img = $(`#cam-${side}`);
  let ticket = null;
  try {
    ticket = await api.ticket(`cameras/${side}/stream`);
  } catch (err) {
    if (!(err instanceof ApiError && err.status === 401)) {
      streamRetry[side] = setTimeout(() => startStream(side), 2000);
      return;
    }
  }
  const q = new URLSearchParams();
  if ($("#overlay").checked) q.set("overlay", "1");
  if (ticket) q.set("token", ticket);
  img.src = `/api/v1/cameras/${side}/stream?${q}`;
}

function startStreams() {
  startStream("left");
  startStream("right");
}

// The size of the last frame each view drew. A stream that restarts (after a login, a
// new ticket, the overlay switched) reports a natural size of 0 until its first frame,
// while the view still shows the last one: a click then is on that frame.
const frameSize = { left: null, right: null };

function frameOf(side, img) {
  if (img.naturalWidth) frameSize[side] = [img.naturalWidth, img.naturalHeight];
  return frameSize[side];
}

// A click on a camera view chooses the object under it: the image pixel under the pointer
// (the frame is drawn whole, letterboxed by object-fit: contain).
function chooseTarget(side, event) {
  const img = event.currentTarget;
  const size = frameOf(side, img);
  if (!size) return;  // no frame seen yet: nothing to choose from
  const [w, h] = size;
  const box = img.getBoundingClientRect();
  const scale = Math.min(box.width / w, box.height / h);
  const u = (event.clientX - box.left - (box.width - w * scale) / 2) / scale;
  const v = (event.clientY - box.top - (box.height - h * scale) / 2) / scale;
  act(`Target chosen in the ${side} view at (${u.toFixed(0)}, ${v.toFixed(0)})`,
    () => api.post("target", { camera: side, u, v }));
}

function watchCameras() {
  for (const side of ["left", "right"]) {
    const img = $(`#cam-${side}`);
    const fig = $(`.cam[data-side="${side}"]`);
    img.addEventListener("click", (e) => chooseTarget(side, e));
    img.addEventListener("error", () => {
      fig.classList.remove("live");
      $(`#cam-${side}-msg`).textContent = "stream lost: reconnecting…";
      streamRetry[side] = setTimeout(() => startStream(side), 1500);
    });
    img.addEventListener("load", () => {
      frameOf(side, img);
      fig.classList.add("live");
    });
  }
  setInterval(() => {
    for (const side of ["left", "right"]) {
      const img = $(`#cam-${side}`);
      if (img.naturalWidth > 0) {
        frameOf(side, img);
        $(`.cam[data-side="${side}"]`).classList.add("live");
      }
    }
  }, 500);
  $("#overlay").addEventListener("change", startStreams);
}

// -- commands ------------------------------------------------------------------------------

let lastPointerStop = 0;

async function estop(source) {
  const button = $("#estop");
  button.classList.add("sent");
  setTimeout(() => button.classList.remove("sent"), 400);
  window.graspd.estopSentAt = performance.now();
  releaseJogs();
  const reason = `dashboard E-stop (${source})`;
  // Both ways at once: the open websocket is the quickest, REST the one that needs nothing.
  const tries = [api.post("stop", { reason })];
  if (socket.open && socket.authed) tries.push(socket.call("rig.stop", { reason }));
  const results = await Promise.allSettled(tries);
  if (results.every((r) => r.status === "rejected")) {
    const err = results[0].reason;
    toast(`E-STOP NOT SENT: ${describe(err)}`, "error", 10000);
    log("error", "operator", `E-stop failed: ${describe(err)}`);
  } else {
    log("error", "operator", `E-STOP (${source})`);
  }
}

async function doReset() {
  await act("Reset", () => api.post("reset"));
}

function currentStep(unit) {
  return steps[unit] ?? DEFAULT_STEP[unit];
}

const jogReleases = new Set();

function releaseJogs() {
  for (const release of jogReleases) release();
}

/** A jog button: a click moves one step; holding it keeps stepping until released. */
function bindJog(btn, action) {
  let held = false;
  let busy = false;
  const release = () => {
    held = false;
    btn.classList.remove("held");
  };
  jogReleases.add(release);
  const run = async (first) => {
    busy = true;
    const t0 = performance.now();
    try {
      await first();
      while (held) {
        const wait = HOLD_DELAY_MS - (performance.now() - t0);
        if (wait > 0) {
          await sleep(wait);
          if (!held) break;
        }
        await action();
      }
    } catch (err) {
      if (err.code !== "clipped") report("Jog", err);
    } finally {
      busy = false;
      release();
    }
  };
  btn.addEventListener("pointerdown", (e) => {
    if (e.button !== 0 || busy) return;
    e.preventDefault();
    if (btn.setPointerCapture) btn.setPointerCapture(e.pointerId);
    held = true;
    btn.classList.add("held");
    run(action);
  });
  for (const ev of ["pointerup", "pointercancel", "lostpointercapture"]) btn.addEventListener(ev, release);
  btn.addEventListener("click", (e) => {
    if (e.detail === 0 && !busy) run(action); // the keyboard's Enter or Space
  });
}

/** A jog's move; one the device clipped to its limits says so (and ends a hold). */
async function jogMove(device, path, body) {
  const r = await api.post(path, body);
  if (r && Array.isArray(r.clipped) && r.clipped.length) {
    toast(`${device}: ${r.clipped.join(", ")} clipped at the limit`, "warn");
    throw new ApiError(0, "clipped", "at the limit");
  }
  return r;
}

function bindJogs(root) {
  for (const btn of root.querySelectorAll("[data-ptu]")) {
    const { ptu, axis } = btn.dataset;
    const sign = Number(btn.dataset.sign);
    bindJog(btn, () => jogMove(`ptu_${ptu}`, `ptu/${ptu}/move_by`, { [axis]: sign * currentStep("deg") }));
  }
  for (const btn of root.querySelectorAll("[data-stand]")) {
    const axis = btn.dataset.stand;
    const sign = Number(btn.dataset.sign);
    bindJog(btn, () => jogMove("stand", "stand/move_by", { [axis]: sign * currentStep("mm-stand") }));
  }
  for (const btn of root.querySelectorAll("[data-arm]")) {
    const axis = btn.dataset.arm;
    const sign = Number(btn.dataset.sign);
    bindJog(btn, () => jogMove("arm", "arm/move_by", { [axis]: sign * currentStep("mm-arm") }));
  }
}

function buildSteps(root) {
  const saved = JSON.parse(localStorage.getItem("graspd.steps") || "{}");
  Object.assign(steps, saved);
  for (const seg of root.querySelectorAll(".seg.step")) {
    const unit = seg.dataset.unit;
    const suffix = unit === "deg" ? "°" : " mm";
    for (const v of STEPS[unit]) {
      const b = document.createElement("button");
      b.type = "button";
      b.textContent = `${v}${suffix}`;
      b.dataset.step = String(v);
      b.addEventListener("click", () => {
        steps[unit] = v;
        localStorage.setItem("graspd.steps", JSON.stringify(steps));
        syncSteps();
      });
      seg.append(b);
    }
  }
  syncSteps();
}

function syncSteps() {
  for (const seg of $$(".seg.step")) {
    const v = currentStep(seg.dataset.unit);
    for (const b of seg.children) b.classList.toggle("active", Number(b.dataset.step) === v);
  }
}

function bindCommands() {
  const stopButton = $("#estop");
  stopButton.addEventListener("pointerdown", (e) => {
    if (e.button !== 0) return;
    lastPointerStop = performance.now();
    estop("button");
  });
  stopButton.addEventListener("click", (e) => {
    // A click that no pointer made (Enter, Space): the pointer's already stopped.
    if (e.detail === 0 && performance.now() - lastPointerStop > 1000) estop("button");
  });
  window.addEventListener(
    "keydown",
    (e) => {
      if (e.key === "Escape" && !e.repeat) {
        e.preventDefault();
        estop("Esc key");
      }
    },
    true,
  );
  $("#reset").addEventListener("click", doReset);
  $("#home").addEventListener("click", () =>
    act("Home", async () => {
      const r = await api.post("home");
      toast(r.done ? "Homed" : "Homing every device…", "info");
    }),
  );
  $("#grasp-start").addEventListener("click", () =>
    act(`Grasp (${$("#method").value})`, async () => {
      const method = $("#method").value;
      const r = await api.post("grasp", { method });
      const g = graspFor(r.id);
      g.method = method;
      renderGrasp();
    }, { quiet: true }),
  );
  $("#grasp-cancel").addEventListener("click", () => act("Cancel grasp", () => api.post("grasp/cancel")));
  initPlace(api, act);
  $("#vergence").addEventListener("click", () => {
    const on = !(rig && rig.control && rig.control.vergence === true);
    act(`Vergence ${on ? "on" : "off"}`, () => api.post("vergence", { on }));
  });
  $("#log-clear").addEventListener("click", () => $("#log").replaceChildren());
  for (const b of $$("#log-filter button")) {
    b.addEventListener("click", () => {
      $$("#log-filter button").forEach((x) => x.classList.toggle("active", x === b));
      $("#log").classList.toggle("only-faults", b.dataset.filter === "faults");
    });
  }
}

// -- tabs, the 3-D view ------------------------------------------------------------------------

function bindJaws(root) {
  root.querySelector("#jaw-open").addEventListener("click", () => act("Jaws open", () => api.post("arm/jaw/open")));
  root.querySelector("#jaw-close").addEventListener("click", () => act("Jaws close", () => api.post("arm/jaw/close")));
  root.querySelector("#jaw-set").addEventListener("click", () => {
    const mm = Number(root.querySelector("#jaw-width").value);
    act(`Jaws to ${mm} mm`, () => api.post("arm/jaw", { mm }));
  });
}

function selectTab(group, name) {
  const tabs = $(`[data-tabs="${group}"]`);
  const tab = tabs && tabs.querySelector(`[data-tab="${name}"]`);
  if (!tab || tab.classList.contains("hidden")) return;
  const card = tabs.closest(".card");
  for (const t of tabs.querySelectorAll("[data-tab]")) t.classList.toggle("active", t === tab);
  for (const p of card.querySelectorAll(":scope > .tab-panel")) p.classList.toggle("active", p.dataset.panel === name);
  if (name === "log") {
    unseenFaults = 0;
    $("#log-badge").classList.add("hidden");
  }
  if (name === "view3d") showView3d();
  if (name === "sim") refreshSim(true);
  if (name === "plots" && plots) requestAnimationFrame(() => plots.resize());
}

function bindTabs() {
  for (const tabs of $$("[data-tabs]")) {
    for (const t of tabs.querySelectorAll("[data-tab]")) {
      t.addEventListener("click", () => selectTab(tabs.dataset.tabs, t.dataset.tab));
    }
  }
}

function showView3d() {
  const box = $("#view3d");
  if (box.querySelector("iframe") || !config) return;
  const viz = config.viz || {};
  if (!viz.port) {
    $("#view3d-msg").textContent =
      "The 3-D view is off (graspd serve --viz-port 0). Start the daemon with --viz-port PORT to see the rig here.";
    return;
  }
  const frame = document.createElement("iframe");
  frame.src = `${location.protocol}//${location.hostname}:${viz.port}/`;
  frame.title = "viser 3-D view";
  box.append(frame);
  $("#view3d-msg").textContent = `viser on port ${viz.port}…`;
}

// -- the simulator ------------------------------------------------------------------------------

let simFilled = false;
let simTimer = null;

async function refreshSim(fill) {
  if (!rig || !rig.simulated) return;
  clearTimeout(simTimer);
  try {
    const [truth, faults] = await Promise.all([api.get("sim/truth"), api.get("sim/faults")]);
    if (fill && !simFilled) {
      const f = $("#sim-object");
      const [x, y, z] = truth.object.base_mm;
      f.x.value = Math.round(x);
      f.y.value = Math.round(y);
      f.z.value = Math.round(z);
      f.shape.value = truth.object.shape;
      const s = $("#sim-stand");
      s.x_mm.value = Math.round(truth.stand.x_mm);
      s.y_mm.value = Math.round(truth.stand.y_mm);
      s.yaw_deg.value = String(Number(((truth.stand.yaw_rad * 180) / Math.PI).toFixed(3)));
      simFilled = true;
    }
    renderFaults(faults.faults);
    setFaultModes(faults.modes || {});
  } catch (err) {
    report("Reading the simulator", err);
  }
  if ($('[data-panel="sim"]').classList.contains("active")) simTimer = setTimeout(() => refreshSim(false), 3000);
}

function renderFaults(faults) {
  const box = $("#sim-faults");
  box.replaceChildren();
  for (const [name, f] of Object.entries(faults)) {
    const span = document.createElement("span");
    span.className = f ? "on" : "";
    span.textContent = f ? `${name}: ${f.mode}${f.count ? ` ×${f.count}` : ""}` : `${name}: ok`;
    box.append(span);
  }
}

function numbers(form, names) {
  const out = {};
  for (const n of names) {
    const raw = form[n].value.trim();
    if (raw !== "") out[n] = Number(raw);
  }
  return out;
}

function setFaultModes(modes) {
  if (JSON.stringify(modes) === JSON.stringify(faultModes)) return;
  faultModes = modes;
  const dev = $("#sim-fault").device;
  const chosen = dev.value;
  dev.replaceChildren(...Object.keys(modes).map((d) => new Option(d, d)));
  if (chosen in modes) dev.value = chosen;
  showModes();
}

function showModes() {
  const f = $("#sim-fault");
  const chosen = f.mode.value;
  f.mode.replaceChildren(...(faultModes[f.device.value] || []).map((x) => new Option(x, x)));
  if ([...f.mode.options].some((o) => o.value === chosen)) f.mode.value = chosen;
}

function bindSim() {
  $("#sim-fault").device.addEventListener("change", showModes);
  $("#sim-object").addEventListener("submit", (e) => {
    e.preventDefault();
    const f = e.target;
    const body = { ...numbers(f, ["x", "y", "z"]), shape: f.shape.value };
    act(`Object placed at ${body.x}, ${body.y}, ${body.z} mm`, () => api.post("sim/object", body));
  });
  $("#sim-stand").addEventListener("submit", (e) => {
    e.preventDefault();
    const body = numbers(e.target, ["x_mm", "y_mm", "yaw_deg"]);
    act(`Stand moved (disturbance) to ${JSON.stringify(body)}`, () => api.post("sim/stand", body));
  });
  $("#sim-bump").addEventListener("submit", (e) => {
    e.preventDefault();
    const f = e.target;
    const body = numbers(f, ["pan_deg", "tilt_deg"]);
    act(`PTU ${f.side.value} bumped ${JSON.stringify(body)}`, () => api.post(`sim/ptu/${f.side.value}/bump`, body));
  });
  $("#sim-fault").addEventListener("submit", async (e) => {
    e.preventDefault();
    const f = e.target;
    const body = { device: f.device.value, mode: f.mode.value };
    if (f.count.value.trim() !== "") body.count = Number(f.count.value);
    const r = await act(`Fault ${body.mode} on ${body.device}`, () => api.post("sim/faults", body));
    if (r) renderFaults(r.faults);
  });
  $("#sim-clear").addEventListener("click", async () => {
    const r = await act("Faults cleared", () => api.del("sim/faults"));
    if (r) renderFaults(r.faults);
  });
}

// -- login ---------------------------------------------------------------------------------------

const UNAUTHORIZED_HELP =
  "Use the token graspd serve printed at start, or the one set by --token, GRASPD_TOKEN or [server] token.";

function openLogin(message) {
  const dialog = $("#login");
  const error = $("#login-error");
  error.classList.toggle("hidden", !message);
  error.textContent = message || "";
  if (!dialog.open) dialog.showModal();
  $("#login-token").focus();
}

function renderWho() {
  $("#who").textContent = api.authed ? "operator · token set" : "read-only";
  $("#who").classList.toggle("authed", api.authed);
  $("#login-open").classList.toggle("hidden", api.authed);
  $("#logout").classList.toggle("hidden", !api.authed);
}

async function login(token) {
  try {
    await api.check(token);
  } catch (err) {
    if (err instanceof ApiError && err.status === 401) {
      openLogin(`401 Unauthorized — the daemon refused this token (${err.message}). ${UNAUTHORIZED_HELP}`);
    } else {
      openLogin(`Could not check the token: ${describe(err)}`);
    }
    return false;
  }
  api.setToken(token);
  pendingBanner = null;
  $("#login").close();
  renderWho();
  renderBanner();
  log("good", "operator", "logged in");
  socket.connect();
  loadConfig(); // with protect_reads it needed the token
  return true;
}

function bindLogin() {
  $("#login-form").addEventListener("submit", (e) => {
    e.preventDefault();
    const token = $("#login-token").value.trim();
    if (token) login(token);
  });
  $("#login-cancel").addEventListener("click", () => $("#login").close());
  $("#login-open").addEventListener("click", () => openLogin());
  $("#logout").addEventListener("click", () => {
    api.setToken(null);
    renderWho();
    log("info", "operator", "logged out");
    socket.connect();
  });
  api.onUnauthorized = (err) => {
    if (api.token) {
      // The daemon no longer takes the saved token (restarted with a new one?).
      api.setToken(null);
      renderWho();
      pendingBanner = `401 Unauthorized: the daemon refused the saved token (${err.message}). Log in again.`;
      renderBanner();
      openLogin(`401 Unauthorized — the daemon refused the saved token (${err.message}). ${UNAUTHORIZED_HELP}`);
      socket.connect();
    } else {
      openLogin(`401 Unauthorized — ${err.message}. Log in with the API token to operate the rig.`);
    }
  };
}

// -- start ------------------------------------------------------------------------------------

async function loadConfig() {
  try {
    config = await api.get("config");
    tolerance = config.control?.tolerance_mm ?? 1.0;
    // The reason line holds the tolerance only while no grasp has said anything there.
    const tol = $("#tol");
    if (tol) tol.textContent = String(tolerance);
    if (plots) plots.tolerance = tolerance;
    const method = config.control?.grasp_method;
    if (method && [...$("#method").options].some((o) => o.value === method)) $("#method").value = method;
  } catch (err) {
    report("Reading the config", err);
  }
}

async function main() {
  window.graspd = { api, socket, estopSentAt: null, state: () => rig, grasp: () => grasp, plots: null };
  bindTabs();
  bindCommands();
  bindSim();
  bindLogin();
  watchCameras();
  plots = new Plots($("#plot-approach"), $("#plot-timing"));
  window.graspd.plots = plots;
  renderWho();
  renderGrasp();
  if (api.token) {
    try {
      await api.check(api.token);
    } catch (err) {
      if (!(err instanceof ApiError && err.status === 401)) report("Checking the token", err);
      // a 401 has opened the login dialog (onUnauthorized)
    }
  } else {
    openLogin();
  }
  await loadConfig();
  try {
    rig = await api.get("state");
    render();
  } catch (err) {
    report("Reading the state", err);
  }
  socket.connect();
}

main();

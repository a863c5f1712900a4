// The hexapod console: wires the API, the state stream, the 3D view, the plots and the controls together.
// States arrive at up to 50 Hz; the page keeps only the newest and draws it on the next animation frame.

import { onTokenNeeded, openStream, request, setToken, token } from "./api.js";
import { Plots } from "./plots.js";
import { RobotView, webglAvailable } from "./scene.js";

const AXES = ["x", "y", "z", "roll", "pitch", "yaw"];
const UNITS = { x: "mm", y: "mm", z: "mm", roll: "°", pitch: "°", yaw: "°" };
// Slider ranges around the home pose (mm, degrees): small on purpose, it is a jog.
const SLIDER_SPAN = { x: 40, y: 40, z: 25, roll: 15, pitch: 15, yaw: 20 };
// Keys: + then − for each axis, in AXES order.
const KEYS = [["q", "a"], ["w", "s"], ["e", "d"], ["r", "f"], ["t", "g"], ["y", "h"]];
const JOG_MIN_INTERVAL_MS = 100;  // a held key repeats ~30/s; one relative goal per 100 ms is plenty
const MAX_EVENTS = 200;

const $ = (id) => document.getElementById(id);
let latest = null;       // the newest state, not yet drawn
let current = null;      // the newest state drawn
let view = null;
let plots = null;
let stream = null;
let lastJog = 0;

// ---------------------------------------------------------------------------------------------- token prompt

let pendingToken = null;
onTokenNeeded((why) => {
  if (pendingToken) return pendingToken;
  pendingToken = new Promise((resolve) => {
    const dialog = $("token-dialog");
    $("token-why").textContent = why;
    $("token-input").value = "";
    dialog.returnValue = "";
    dialog.addEventListener("close", () => {
      pendingToken = null;
      const value = $("token-input").value.trim();
      if (dialog.returnValue === "ok" && value) {
        setToken(value);
        resolve(true);
      } else resolve(false);
    }, { once: true });
    dialog.showModal();
  });
  return pendingToken;
});

$("token-button").addEventListener("click", () => {
  $("token-why").textContent = "Enter the observe token (to watch) or the command token (to move the robot).";
  $("token-input").value = "";
  $("token-dialog").showModal();
});
$("token-form").addEventListener("submit", () => {
  const value = $("token-input").value.trim();
  if (value && !pendingToken) {
    setToken(value);
    stream?.restart();
  }
});
$("token-forget").addEventListener("click", () => {
  setToken(null);
  $("token-dialog").close("forget");
  log("token", "forgotten; this tab has none now");
});

// ---------------------------------------------------------------------------------------------------- events

function clock(stamp) {
  const d = stamp ? new Date(stamp * 1000) : new Date();
  return d.toLocaleTimeString([], { hour12: false }) + "." + String(d.getMilliseconds()).padStart(3, "0");
}

function log(kind, text, stamp) {
  const item = document.createElement("li");
  item.dataset.kind = kind;
  const time = document.createElement("time");
  time.textContent = clock(stamp);
  const k = document.createElement("span");
  k.className = "kind";
  k.textContent = kind;
  item.append(time, k, document.createTextNode(text));
  const list = $("events");
  list.prepend(item);
  while (list.children.length > MAX_EVENTS) list.lastElementChild.remove();
}

function fmtPose(p) {
  return AXES.map((a) => `${a} ${p[a].toFixed(a.length > 1 && UNITS[a] === "°" ? 2 : 1)}`).join(" ");
}

function onEvent(e) {
  switch (e.kind) {
    case "mode": log("mode", `${e.previous} → ${e.mode}${e.reason ? ` (${e.reason})` : ""}`, e.stamp); break;
    case "fault": log("fault", `${e.code}: ${e.message}`, e.stamp); break;
    case "goal_accepted": log("goal", `${e.id} accepted: ${fmtPose(e.pose)} in ${e.duration.toFixed(2)} s`, e.stamp); break;
    case "goal_finished": log("goal", `${e.id} ${e.result}`, e.stamp); break;
    case "goal_replaced": log("goal", `${e.id} replaced by ${e.by}`, e.stamp); break;
    case "goal_ended": log("goal", `${e.id} ended`, e.stamp); break;
    case "link": log("link", e.connected ? "up" : "down", e.stamp); break;
    case "unavailable": log("refused", `daemon unavailable: ${e.message}`, e.stamp); break;
    default: log(e.kind, JSON.stringify(e), e.stamp);
  }
}

// -------------------------------------------------------------------------------------------------- refusals

function showRefusal(element, what, response) {
  element.replaceChildren();
  if (!response) { element.hidden = true; return; }
  const d = response.body?.detail ?? { error: `http_${response.status}`, message: "no detail" };
  const head = document.createElement("p");
  head.style.margin = "0";
  const code = document.createElement("strong");
  code.textContent = `${what} refused (${d.error})`;
  head.append(code, document.createTextNode(`: ${d.message}`));
  element.append(head);
  const extra = [];
  if (Array.isArray(d.arms) && d.arms.length) extra.push(`arms ${d.arms.join(", ")}`);
  if (typeof d.at === "number") extra.push(`at ${(d.at * 100).toFixed(0)} % of the path`);
  if (d.minimum_duration !== undefined) extra.push(`minimum duration ${d.minimum_duration} s (${d.limit})`);
  if (extra.length) {
    const p = document.createElement("p");
    p.style.margin = ".2rem 0 0";
    p.textContent = extra.join("; ");
    element.append(p);
  }
  if (Array.isArray(d.reasons) && d.reasons.length) {
    const ul = document.createElement("ul");
    for (const r of d.reasons) { const li = document.createElement("li"); li.textContent = r; ul.append(li); }
    element.append(ul);
  }
  if (response.status === 403) {
    const p = document.createElement("p");
    p.textContent = "This tab holds the observe token: enter the command token (Token…) to move the robot.";
    element.append(p);
  }
  element.hidden = false;
  log("refused", `${what}: ${d.error}: ${d.message}`);
}

// -------------------------------------------------------------------------------------------------- commands

async function command(name) {
  const r = await request("POST", `/v1/${name}`);
  const ok = r.status >= 200 && r.status < 300;
  showRefusal($("command-refusal"), name, ok ? null : r);
  if (ok) log("command", `${name} → ${r.body.mode}`);
}
for (const name of ["enable", "disable", "stop", "reset"]) $(name).addEventListener("click", () => command(name));
$("fault-reset").addEventListener("click", () => command("reset"));

async function goal(body, where, what) {
  const r = await request("POST", "/v1/goal", body);
  const ok = r.status === 202;
  showRefusal(where, what, ok ? null : r);
  return ok;
}

function jog(axis, sign) {
  const now = performance.now();
  if (now - lastJog < JOG_MIN_INTERVAL_MS) return;
  lastJog = now;
  const step = Number($("jog-step").value);
  const pose = Object.fromEntries(AXES.map((a) => [a, a === axis ? sign * step : 0]));
  goal({ pose, relative: true }, $("jog-refusal"), `jog ${axis} ${sign > 0 ? "+" : "−"}${step}`);
}

// The pose sliders and goal fields start from: the commanded pose while enabled, else the measured one.
function targetPose() {
  const s = current;
  return s?.commanded?.pose ?? s?.measured?.pose ?? null;
}

function buildJog(home) {
  const box = $("jog");
  for (const [i, axis] of AXES.entries()) {
    const label = document.createElement("label");
    label.htmlFor = `slider-${axis}`;
    label.textContent = `${axis} (${UNITS[axis]})`;
    const minus = document.createElement("button");
    minus.type = "button";
    minus.textContent = "−";
    minus.setAttribute("aria-label", `jog ${axis} minus one step (key ${KEYS[i][1].toUpperCase()})`);
    minus.addEventListener("click", () => jog(axis, -1));
    const plus = document.createElement("button");
    plus.type = "button";
    plus.textContent = "+";
    plus.setAttribute("aria-label", `jog ${axis} plus one step (key ${KEYS[i][0].toUpperCase()})`);
    plus.addEventListener("click", () => jog(axis, +1));
    const slider = document.createElement("input");
    slider.type = "range";
    slider.id = `slider-${axis}`;
    slider.min = String(home[axis] - SLIDER_SPAN[axis]);
    slider.max = String(home[axis] + SLIDER_SPAN[axis]);
    slider.step = "0.5";
    slider.value = String(home[axis]);
    const out = document.createElement("output");
    out.id = `value-${axis}`;
    out.htmlFor = slider.id;
    slider.addEventListener("input", () => { out.textContent = Number(slider.value).toFixed(1); });
    slider.addEventListener("change", () => {
      const base = targetPose();
      if (!base) return;
      const pose = { ...base, [axis]: Number(slider.value) };
      goal({ pose }, $("jog-refusal"), `${axis} to ${slider.value}`);
    });
    box.append(label, minus, slider, plus, out);
  }
}

function syncSliders() {
  const pose = targetPose();
  if (!pose) return;
  for (const axis of AXES) {
    const slider = $(`slider-${axis}`);
    if (document.activeElement === slider || slider.matches(":active")) continue;  // the user holds it
    slider.value = String(pose[axis]);
    $(`value-${axis}`).textContent = pose[axis].toFixed(1);
  }
}

function buildGoalForm(home) {
  const fields = document.querySelector("#goal .fields");
  for (const axis of AXES) {
    const label = document.createElement("label");
    label.textContent = `${axis} (${UNITS[axis]})`;
    const input = document.createElement("input");
    input.type = "number";
    input.name = axis;
    input.step = "any";
    input.required = true;
    input.value = String(Number(home[axis].toFixed(3)));
    label.append(input);
    fields.append(label);
  }
  $("goal").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const form = ev.target;
    const pose = Object.fromEntries(AXES.map((a) => [a, Number(form.elements[a].value)]));
    const body = { pose, relative: form.elements.relative.checked };
    if (form.elements.duration.value !== "") body.duration = Number(form.elements.duration.value);
    goal(body, $("goal-refusal"), "goal");
  });
  $("goal-from-measured").addEventListener("click", () => {
    const pose = current?.measured?.pose;
    if (!pose) return;
    for (const a of AXES) $("goal").elements[a].value = String(Number(pose[a].toFixed(3)));
  });
}

document.addEventListener("keydown", (ev) => {
  if (ev.ctrlKey || ev.metaKey || ev.altKey || $("token-dialog").open) return;
  const t = ev.target;
  if (t instanceof HTMLInputElement || t instanceof HTMLSelectElement || t instanceof HTMLTextAreaElement) return;
  if (ev.key === "Escape") { command("stop"); ev.preventDefault(); return; }
  const key = ev.key.toLowerCase();
  for (const [i, [up, down]] of KEYS.entries()) {
    if (key === up || key === down) {
      jog(AXES[i], key === up ? +1 : -1);
      ev.preventDefault();
      return;
    }
  }
});

// ----------------------------------------------------------------------------------------------------- state

function showState(s) {
  $("mode").textContent = s.mode;
  $("mode").dataset.mode = s.mode;
  const link = $("link-status");
  link.textContent = s.link.connected ? `link up ${s.link.port ?? ""}`.trim() : "link down";
  link.dataset.ok = String(s.link.connected);
  const fault = $("fault");
  if (s.fault) {
    $("fault-code").textContent = s.fault.code;
    $("fault-message").textContent = s.fault.message;
  }
  fault.hidden = !s.fault;
  $("enable").disabled = s.mode !== "disabled";
  $("stop").disabled = !(s.mode === "enabled" || s.mode === "moving");
  $("reset").disabled = s.mode !== "fault";
  for (const [row, reading] of [["pose-measured", s.measured], ["pose-commanded", s.commanded]]) {
    const cells = $(row).querySelectorAll("td");
    AXES.forEach((a, i) => { cells[i].textContent = reading ? reading.pose[a].toFixed(1) : "–"; });
  }
  $("tracking-error").textContent = s.tracking_error == null ? "–" : s.tracking_error.toFixed(2);
  $("loop-rate").textContent = s.loop.rate_hz == null ? "–" : s.loop.rate_hz.toFixed(0);
  $("latency").textContent = s.loop.latency_p99_us == null ? "–" : s.loop.latency_p99_us.toFixed(0);
  if (s.warnings !== undefined) {  // GET /v1/state's own; the stream's states leave them out
    const warnings = $("warnings");
    warnings.textContent = s.warnings.join(" · ");
    warnings.hidden = !s.warnings.length;
  }
}

function frame(now) {
  if (latest) {
    current = latest;
    latest = null;
    showState(current);
    syncSliders();
    if (view) {
      view.update(current);
    }
  }
  if (view && view.render() && current?.measured) $("scene").dataset.drawn = "true";
  plots?.draw(now);
  requestAnimationFrame(frame);
}

async function main() {
  let r = await request("GET", "/v1/geometry");
  while (r.status === 401 || r.status === 403 || r.status === 0) {
    $("stream-status").textContent = r.status === 0 ? "daemon unreachable" : "token needed";
    await new Promise((resolve) => setTimeout(resolve, 1000));
    r = await request("GET", "/v1/geometry");
  }
  if (r.status !== 200) {
    log("refused", `GET /v1/geometry: ${r.status} ${JSON.stringify(r.body)}`);
    return;
  }
  const geometry = r.body;
  const first = await request("GET", "/v1/state");
  if (first.status === 200) {
    $("robot").textContent = first.body.robot;
    latest = first.body;
  }
  buildJog(geometry.home);
  buildGoalForm(geometry.home);
  if (webglAvailable()) {
    view = new RobotView($("scene"), geometry);
  } else {
    const p = document.createElement("p");
    p.textContent = "This browser has no WebGL: the 3D view is off. Everything else works.";
    $("scene").append(p);
  }
  plots = new Plots($("plots"));
  $("plot-window").addEventListener("change", (ev) => plots.setWindow(Number(ev.target.value)));
  stream = openStream({
    onState: (s) => { latest = s; plots.push(s); },
    onEvent,
    onStatus: (text, ok) => { $("stream-status").textContent = text; $("stream-status").dataset.ok = String(ok); },
  });
  log("console", token() ? "started with the token of this tab" : "started");
  requestAnimationFrame(frame);
}

main();

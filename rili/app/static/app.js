// The page of `rili app`: start a session, show the robot's arrangement, let the person build
// a tower by clicking blocks (bottom first), submit it, repeat. All state lives on the server;
// the page only keeps the session's token (in the address and in localStorage) so that a
// reload, or a restarted server, brings the person back to the interaction they were at.
"use strict";

const STORE_KEY = "rili-app-session";
const TABLE_H = 330, BLOCK = 56, PAD = 6;

const $ = (id) => document.getElementById(id);
let config = null;      // GET /api/config
let token = null;       // the session's secret
let state = null;       // GET /api/sessions/{token}
let tower = [];         // block names placed so far, bottom first
let busy = false;       // a submission is on its way

async function api(method, path, body) {
  const response = await fetch(path, {
    method,
    headers: body === undefined ? {} : { "Content-Type": "application/json" },
    body: body === undefined ? undefined : JSON.stringify(body),
  });
  let data = null;
  try { data = await response.json(); } catch (_) { /* not JSON */ }
  if (!response.ok) {
    const error = new Error((data && data.error) || `${response.status} ${response.statusText}`);
    error.status = response.status;
    throw error;
  }
  return data;
}

function show(screen) {
  for (const id of ["start", "game", "thanks"]) $(id).hidden = id !== screen;
}

function setStatus(text) { $("status").textContent = text; }

function showError(text) {
  $("error").textContent = text || "";
  $("error").hidden = !text;
}

function colorOf(name) {
  return config.blocks.find((b) => b.name === name).color;
}

function remember(newToken) {
  token = newToken;
  if (token) {
    localStorage.setItem(STORE_KEY, token);
    history.replaceState(null, "", `#s=${encodeURIComponent(token)}`);
  } else {
    localStorage.removeItem(STORE_KEY);
    history.replaceState(null, "", location.pathname);
  }
}

// ------------------------------------------------------------------ start
function fillStartForm() {
  const select = $("condition");
  select.innerHTML = "";
  for (const c of config.conditions) {
    const option = document.createElement("option");
    option.value = c;
    option.textContent = c === "transfer" ? "transfer (RILI-Transfer)" : c;
    option.selected = c === config.default_condition;
    select.appendChild(option);
  }
  $("dynamics-list").innerHTML = config.dynamics.map((d) => `<option value="${d}">`).join("");
  $("interactions").value = config.study_interactions;
  $("interactions").max = config.max_interactions;
}

async function startSession(request) {
  showError("");
  setStatus("The robot is arranging the blocks…");
  try {
    const created = await api("POST", "/api/sessions", request);
    remember(created.token);
    enter(created);
  } catch (error) {
    setStatus("");
    alert(error.message);
  }
}

// ------------------------------------------------------------------- game
function enter(newState) {
  state = newState;
  tower = [];
  showError("");
  if (state.finished) {
    setStatus("");
    show("thanks");
    return;
  }
  show("game");
  const study = state.mode === "study";
  $("counter").textContent = study
    ? `Tower ${state.interaction} of ${state.planned}`
    : `Tower ${state.interaction}`;
  setStatus(study ? `Participant ${state.participant}` : "Free play");
  $("leave").hidden = false;
  drawTable();
  drawTower();
  drawPlot();
}

function drawTable() {
  const table = $("table");
  const width = table.clientWidth || 400;
  const gap = (width - state.blocks.length * BLOCK) / (state.blocks.length + 1);
  // Re-use the block elements so that a new arrangement slides in (CSS transition on `top`).
  state.blocks.forEach((block, i) => {
    let el = table.querySelector(`[data-block="${block.name}"]`);
    if (!el) {
      el = document.createElement("button");
      el.type = "button";
      el.className = "block";
      el.dataset.block = block.name;
      el.style.background = colorOf(block.name);
      el.style.top = `${PAD}px`;
      el.addEventListener("click", () => place(block.name));
      table.appendChild(el);
    }
    el.style.left = `${gap + i * (BLOCK + gap)}px`;
    el.dataset.distance = String(block.distance);
    const top = PAD + block.distance * (TABLE_H - BLOCK - 2 * PAD);
    requestAnimationFrame(() => { el.style.top = `${top}px`; });
    el.setAttribute("aria-label", `${block.name} block, ${Math.round(block.distance * 100)}% of the way to you`);
    el.title = `${block.name}`;
  });
  refreshUsed();
}

function refreshUsed() {
  for (const el of $("table").querySelectorAll(".block")) {
    const used = tower.includes(el.dataset.block);
    el.classList.toggle("used", used);
    el.disabled = used || busy;
  }
  $("submit").disabled = busy || tower.length !== state.blocks.length;
  $("undo").disabled = busy || tower.length === 0;
  $("clear").disabled = busy || tower.length === 0;
}

function drawTower() {
  const el = $("tower");
  el.innerHTML = "";
  for (let position = 0; position < state.blocks.length; position++) {
    const slot = document.createElement("div");
    slot.className = "slot";
    const name = tower[position];
    if (name) {
      slot.classList.add("filled");
      slot.style.background = colorOf(name);
      slot.dataset.placed = name;
      slot.title = `${name}: click to take it and the blocks above it back`;
      slot.addEventListener("click", () => { if (!busy) { tower = tower.slice(0, position); drawTower(); } });
    }
    el.appendChild(slot);
  }
  refreshUsed();
}

function place(name) {
  if (busy || tower.includes(name) || tower.length >= state.blocks.length) return;
  tower.push(name);
  drawTower();
}

async function submit() {
  if (busy || tower.length !== state.blocks.length) return;
  busy = true;
  refreshUsed();
  showError("");
  setStatus("The robot is looking at your tower…");
  try {
    const next = await api("POST", `/api/sessions/${encodeURIComponent(token)}/towers`,
      { interaction: state.interaction, tower });
    busy = false;
    enter(next);
  } catch (error) {
    busy = false;
    showError(error.message);
    if (error.status === 409 || error.status === 404) {
      // The session moved on (another tab, a repeated click): show where it stands now.
      await resume().catch(() => {});
    } else {
      refreshUsed();
    }
  }
}

// An inline SVG of the reward of every tower so far (play mode only).
function drawPlot() {
  const rewards = state.rewards;
  const wrap = $("plot-wrap");
  if (!rewards || rewards.length === 0) { wrap.hidden = true; return; }
  wrap.hidden = false;
  const svg = $("plot");
  const W = 520, H = 170, L = 46, R = 10, T = 10, B = 28;
  const n = Math.max(rewards.length, 10);
  const x = (i) => L + (i / Math.max(n - 1, 1)) * (W - L - R);
  const y = (r) => T + (-r / 800) * (H - T - B);
  let out = "";
  for (const r of [0, -200, -400, -600, -800]) {
    out += `<line x1="${L}" x2="${W - R}" y1="${y(r)}" y2="${y(r)}" stroke="#ddd"/>`;
    out += `<text x="${L - 6}" y="${y(r) + 4}" text-anchor="end" font-size="11" fill="#666">${r}</text>`;
  }
  out += `<text x="${(L + W - R) / 2}" y="${H - 4}" text-anchor="middle" font-size="11" fill="#666">tower</text>`;
  const points = rewards.map((r, i) => `${x(i).toFixed(1)},${y(r).toFixed(1)}`).join(" ");
  out += `<polyline points="${points}" fill="none" stroke="#2f6fb5" stroke-width="2"/>`;
  rewards.forEach((r, i) => {
    out += `<circle cx="${x(i).toFixed(1)}" cy="${y(r).toFixed(1)}" r="3.5" fill="#2f6fb5"><title>tower ${i + 1}: ${r}</title></circle>`;
  });
  svg.innerHTML = out;
}

// ------------------------------------------------------------------ wiring
async function resume() {
  const data = await api("GET", `/api/sessions/${encodeURIComponent(token)}`);
  enter(data);
}

function leave() {
  if (state && state.mode === "study" && !state.finished &&
      !confirm("Leave this study session? It stays saved, but this browser forgets it.")) return;
  remember(null);
  state = null;
  setStatus("");
  show("start");
}

async function main() {
  config = await api("GET", "/api/config");
  fillStartForm();
  $("play").addEventListener("click", () => startSession({ mode: "play", condition: config.default_condition }));
  $("study-form").addEventListener("submit", (event) => {
    event.preventDefault();
    startSession({
      mode: "study",
      participant: $("participant").value.trim(),
      condition: $("condition").value,
      dynamics: $("dynamics").value.trim(),
      interactions: Number($("interactions").value),
    });
  });
  $("submit").addEventListener("click", submit);
  $("undo").addEventListener("click", () => { if (!busy) { tower.pop(); drawTower(); } });
  $("clear").addEventListener("click", () => { if (!busy) { tower = []; drawTower(); } });
  $("leave").addEventListener("click", leave);
  $("again").addEventListener("click", leave);

  const fromHash = new URLSearchParams(location.hash.slice(1)).get("s");
  const saved = fromHash || localStorage.getItem(STORE_KEY);
  if (saved) {
    token = saved;
    try {
      await resume();
      remember(saved);
      return;
    } catch (error) {
      if (error.status !== 404) { setStatus(`Cannot reach the server: ${error.message}`); return; }
      remember(null);  // a session of another database: start afresh
    }
  }
  show("start");
}

main().catch((error) => setStatus(`Cannot start: ${error.message}`));

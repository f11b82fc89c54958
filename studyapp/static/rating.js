// Participant rating form: one screen per block, submissions queued offline.
//
// Every screen submission gets a client id (crypto.randomUUID()) once, when the participant
// taps "Submit"; it is written to localStorage *before* the first send and removed only when
// the server answers 2xx. The screen is one POST (every item of the block, stored all or
// nothing); retries reuse the same id, so the server stores each rating once. A block shows
// "saved" only after the server confirmed it.
(function () {
  "use strict";
  const root = document.getElementById("rating-app");
  if (!root) return;
  const endpoint = root.dataset.endpoint;
  const key = "crowdnav-rating-queue:" + root.dataset.token;
  const RETRY_MS = 4000;
  let flushing = false;

  function newId() {
    if (window.crypto && crypto.randomUUID) return crypto.randomUUID();
    // randomUUID needs a secure context; fall back to getRandomValues (RFC 4122 v4).
    const b = crypto.getRandomValues(new Uint8Array(16));
    b[6] = (b[6] & 0x0f) | 0x40; b[8] = (b[8] & 0x3f) | 0x80;
    const h = Array.from(b, (x) => x.toString(16).padStart(2, "0")).join("");
    return h.slice(0, 8) + "-" + h.slice(8, 12) + "-" + h.slice(12, 16) + "-" +
      h.slice(16, 20) + "-" + h.slice(20);
  }
  function load() {
    try { return JSON.parse(localStorage.getItem(key) || "[]"); } catch (e) { return []; }
  }
  function store(q) { localStorage.setItem(key, JSON.stringify(q)); }

  function section(block) { return root.querySelector('.rate-block[data-block="' + block + '"]'); }
  function setState(block, state, text) {
    const sec = section(block);
    if (!sec) return;
    sec.dataset.state = state;
    const st = sec.querySelector(".status");
    st.className = "status " + state;
    st.textContent = text;
    const done = state === "saved" || state === "queued" || state === "sending";
    sec.querySelectorAll("input, button").forEach((el) => { el.disabled = done; });
    showCurrent();
  }
  function showCurrent() {
    // Show every block already handled (collapsed) and the first one still to rate.
    let shown = false;
    root.querySelectorAll(".rate-block").forEach((sec) => {
      const open = !sec.dataset.state || sec.dataset.state === "error";
      sec.querySelector(".rate-fields").hidden = !open || shown;
      sec.hidden = open && shown;
      if (open) shown = true;
    });
    const waiting = document.getElementById("rate-waiting");
    if (waiting) {
      waiting.hidden = shown;
      const all = Array.from(root.querySelectorAll(".rate-block"));
      const allSaved = all.length > 0 && all.every((s) => s.dataset.state === "saved");
      if (!shown && allSaved && Number(root.dataset.pending || 0) === 0) {
        waiting.innerHTML = '<p id="all-done">All your ratings are in. Thank you!</p>';
      }
    }
  }

  // One queue entry per rating screen: {id, block, blockId, values, queued_at}, sent as one
  // POST to <endpoint>/<blockId>/ratings with {values, client_submission_id: id}.
  async function sendScreen(entry) {
    try {
      const res = await fetch(endpoint + "/" + entry.blockId + "/ratings", {
        method: "POST",
        headers: { "Content-Type": "application/json", "Accept": "application/json" },
        body: JSON.stringify({ values: entry.values, client_submission_id: entry.id }),
        credentials: "same-origin",
      });
      if (res.ok) return { state: "saved" };
      if (res.status >= 400 && res.status < 500 && res.status !== 408 && res.status !== 429) {
        let msg = "Could not be saved (" + res.status + ").";
        try {
          const body = await res.json();
          if (body.detail) msg += " " + (typeof body.detail === "string" ? body.detail
            : body.detail.map((d) => (d.loc || []).slice(-1) + ": " + d.msg).join("; "));
        } catch (e) { /* not JSON */ }
        return { state: "error", msg: msg };
      }
      return { state: "retry" };
    } catch (e) {
      return { state: "offline" };
    }
  }

  function drop(entry) { store(load().filter((x) => x.id !== entry.id)); }

  async function flush() {
    if (flushing) return;
    flushing = true;
    try {
      for (const entry of load()) {
        const r = await sendScreen(entry);
        if (r.state === "error") {
          drop(entry);
          setState(entry.block, "error", r.msg + " Please tell the experimenter.");
        } else if (r.state === "saved") {
          drop(entry);
          setState(entry.block, "saved", "Saved \u2713");
        } else if (r.state === "offline") {
          setState(entry.block, "queued", "Not sent yet: no connection. It will be sent " +
            "automatically when you are back online.");
        } else {
          setState(entry.block, "queued", "Not sent yet (server busy). Retrying\u2026");
        }
      }
    } finally {
      flushing = false;
    }
  }

  root.querySelectorAll("form.rate-form").forEach((form) => {
    form.addEventListener("submit", (ev) => {
      ev.preventDefault();
      const sec = form.closest(".rate-block");
      const block = sec.dataset.block;
      const blockId = Number(sec.dataset.blockId);
      const data = new FormData(form);
      const keys = (form.dataset.required || "").split(" ").filter(Boolean);
      if (keys.some((k) => !data.get(k))) {
        setState(block, "error", "Please choose a value for every question.");
        return;
      }
      const id = newId();
      const values = {};
      keys.forEach((k) => { values[k] = Number(data.get(k)); });
      const entry = { id: id, block: block, blockId: blockId, values: values,
        queued_at: new Date().toISOString() };
      const q = load();
      q.push(entry);
      store(q);
      setState(block, navigator.onLine ? "sending" : "queued", navigator.onLine
        ? "Sending\u2026" : "Not sent yet: you are offline. It will be sent automatically " +
          "when you are back online.");
      flush();
    });
  });

  // Blocks submitted earlier on this phone but not yet confirmed.
  for (const item of load()) setState(item.block, "queued", "Not sent yet. Retrying\u2026");
  showCurrent();
  window.addEventListener("online", flush);
  setInterval(flush, RETRY_MS);
  flush();

  // Nothing to rate yet and nothing queued: look for newly opened blocks now and then.
  const reloadMs = Number(root.dataset.reloadMs || 0);
  if (reloadMs > 0) {
    setInterval(() => {
      const waiting = document.getElementById("rate-waiting");
      if (navigator.onLine && load().length === 0 && waiting && !waiting.hidden &&
          Number(root.dataset.pending || 0) > 0) {
        location.reload();
      }
    }, reloadMs);
  }
})();

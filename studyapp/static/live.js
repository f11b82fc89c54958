// Live view: server-sent events from data-stream (10 per second), drawn with field.js.
"use strict";
(function () {
  var canvas = document.getElementById("field");
  if (!canvas || !window.EventSource) return;
  var field = CrowdField.make(canvas), path = [], last = null;
  var state = document.getElementById("state"), clock = document.getElementById("clock");
  var steptime = document.getElementById("steptime"), controls = document.getElementById("live-controls");
  var resume = document.getElementById("resume-form"), done = document.getElementById("done");
  field.draw(path, null, "waiting for the robot ...");
  var es = new EventSource(canvas.dataset.stream);
  es.onmessage = function (ev) {
    var m = JSON.parse(ev.data);
    m.samples.forEach(function (f) { path.push([f.x, f.y]); last = f; });
    state.textContent = m.state + (m.error ? " (" + m.error + ")" : "");
    state.className = "run-state " + m.state;
    if (last) {
      clock.textContent = last.t.toFixed(1) + " s, " + m.n + " samples";
      if (last.ms !== null) steptime.textContent = " · planner step " + last.ms.toFixed(1) + " ms";
    }
    if (resume) resume.hidden = m.state !== "paused";  // observers get no controls
    if (!m.live) { controls.hidden = true; done.hidden = false; es.close(); }
    field.draw(path, last, last ? "t = " + last.t.toFixed(1) + " s · " + m.state : m.state);
  };
})();

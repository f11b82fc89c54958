// Replay: the run's log from data-log, a time slider and play/pause, drawn with field.js.
"use strict";
(function () {
  var canvas = document.getElementById("field");
  if (!canvas) return;
  var field = CrowdField.make(canvas), slider = document.getElementById("slider");
  var play = document.getElementById("play"), clock = document.getElementById("clock");
  var frames = [], timer = null;
  function show(i) {
    var f = frames[i]; if (!f) { field.draw([], null, "no samples"); return; }
    var end = frames[frames.length - 1].t;
    field.draw(frames.slice(0, i + 1).map(function (q) { return [q.x, q.y]; }), f,
               "replay t = " + f.t.toFixed(1) + " s of " + end.toFixed(1) + " s");
    clock.textContent = f.t.toFixed(1) + " s";
  }
  function stop() { if (timer) { clearInterval(timer); timer = null; play.textContent = "Play"; } }
  slider.addEventListener("input", function () { stop(); show(+slider.value); });
  play.addEventListener("click", function () {
    if (timer) { stop(); return; }
    if (+slider.value >= frames.length - 1) slider.value = 0;
    play.textContent = "Pause";
    timer = setInterval(function () {
      var i = +slider.value + 1;
      if (i >= frames.length) { stop(); return; }
      slider.value = i; show(i);
    }, 100);
  });
  fetch(canvas.dataset.log, { credentials: "same-origin" }).then(function (r) { return r.json(); }).then(function (log) {
    frames = log.samples; slider.max = Math.max(0, frames.length - 1); show(0);
    var ul = document.getElementById("events");
    log.events.forEach(function (e) { var li = document.createElement("li"); li.textContent = e.t.toFixed(1) + " s: " + e.kind + (e.detail ? " (" + e.detail + ")" : ""); ul.appendChild(li); });
  });
})();

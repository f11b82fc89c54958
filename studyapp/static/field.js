// Drawing the 10 m x 9 m field on a canvas (shared by live.js and replay.js).
// A frame: {x, y, h (heading rad), t (s), g: [[[x, y], ...], ...] group spaces,
//           p: [[id, x, y, vx, vy], ...] people}.
// The canvas carries data-field-w/-h (m) and data-goal ("x,y" in m).
"use strict";
window.CrowdField = (function () {
  function make(canvas) {
    var W = parseFloat(canvas.dataset.fieldW), H = parseFloat(canvas.dataset.fieldH);
    var goal = (canvas.dataset.goal || "").split(",").map(parseFloat);
    var ctx = canvas.getContext("2d"), padL = 44, padB = 40, padT = 34, padR = 14;
    var s = Math.min((canvas.width - padL - padR) / W, (canvas.height - padT - padB) / H);
    function px(x, y) { return [padL + x * s, padT + (H - y) * s]; }
    function poly(points) {
      ctx.beginPath();
      points.forEach(function (q, k) { var p = px(q[0], q[1]); if (k) ctx.lineTo(p[0], p[1]); else ctx.moveTo(p[0], p[1]); });
    }
    function grid() {
      ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, canvas.width, canvas.height);
      ctx.strokeStyle = "#e3e7ec"; ctx.lineWidth = 1; ctx.font = "14px system-ui"; ctx.fillStyle = "#5b6572";
      ctx.textAlign = "center"; ctx.textBaseline = "top";
      for (var i = 0; i <= W; i++) {
        var a = px(i, 0), b = px(i, H); ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
        ctx.fillText(i, a[0], a[1] + 4);
      }
      ctx.textAlign = "right"; ctx.textBaseline = "middle";
      for (var j = 0; j <= H; j++) {
        var c = px(0, j), d = px(W, j); ctx.beginPath(); ctx.moveTo(c[0], c[1]); ctx.lineTo(d[0], d[1]); ctx.stroke();
        ctx.fillText(j, c[0] - 6, c[1]);
      }
      ctx.textAlign = "center"; ctx.textBaseline = "alphabetic";
      ctx.fillText("x (m)", padL + W * s / 2, canvas.height - 4);
      ctx.save(); ctx.translate(12, padT + H * s / 2); ctx.rotate(-Math.PI / 2); ctx.fillText("y (m)", 0, 0); ctx.restore();
      ctx.strokeStyle = "#1d232b"; ctx.lineWidth = 2; var o = px(0, H); ctx.strokeRect(o[0], o[1], W * s, H * s);
      if (goal.length === 2 && isFinite(goal[0])) {
        var g = px(goal[0], goal[1]), r = 0.5 * s;  // the 0.5 m goal radius
        ctx.beginPath(); ctx.arc(g[0], g[1], r, 0, 2 * Math.PI); ctx.setLineDash([6, 4]);
        ctx.strokeStyle = "#1b7a3a"; ctx.lineWidth = 2; ctx.stroke(); ctx.setLineDash([]);
        ctx.beginPath(); ctx.moveTo(g[0] - 8, g[1] - 8); ctx.lineTo(g[0] + 8, g[1] + 8); ctx.moveTo(g[0] + 8, g[1] - 8); ctx.lineTo(g[0] - 8, g[1] + 8); ctx.stroke();
        ctx.fillStyle = "#1b7a3a"; ctx.font = "bold 14px system-ui"; ctx.fillText("goal", g[0], g[1] - r - 6);
      }
    }
    function banner(text) {
      ctx.font = "bold 16px system-ui"; ctx.textAlign = "left"; ctx.textBaseline = "middle"; ctx.fillStyle = "#1d232b";
      ctx.fillText(text, padL, padT / 2);
    }
    function draw(path, f, label) {
      grid();
      if (label) banner(label);
      if (!f) return;
      var o = px(0, H);  // draw inside the field outline only
      ctx.save(); ctx.beginPath(); ctx.rect(o[0], o[1], W * s, H * s); ctx.clip();
      (f.g || []).forEach(function (shape) {
        if (!shape.length) return;
        poly(shape); ctx.closePath(); ctx.fillStyle = "rgba(240,160,64,0.25)"; ctx.fill();
        ctx.strokeStyle = "#d98a20"; ctx.lineWidth = 2; ctx.stroke();
      });
      (f.p || []).forEach(function (q) {
        var p = px(q[1], q[2]); ctx.beginPath(); ctx.arc(p[0], p[1], 0.25 * s, 0, 2 * Math.PI);
        ctx.fillStyle = "#a32020"; ctx.fill();
        var e = px(q[1] + q[3] * 0.8, q[2] + q[4] * 0.8); ctx.beginPath(); ctx.moveTo(p[0], p[1]); ctx.lineTo(e[0], e[1]);
        ctx.strokeStyle = "#a32020"; ctx.lineWidth = 2; ctx.stroke();
      });
      if (path.length > 1) {
        poly(path); ctx.strokeStyle = "rgba(31,95,191,0.7)"; ctx.lineWidth = 3; ctx.stroke();
        var st = px(path[0][0], path[0][1]); ctx.fillStyle = "#1f5fbf"; ctx.fillRect(st[0] - 5, st[1] - 5, 10, 10);
      }
      var r = px(f.x, f.y), R = 0.3 * s;
      ctx.beginPath(); ctx.arc(r[0], r[1], R, 0, 2 * Math.PI); ctx.fillStyle = "#1f5fbf"; ctx.fill();
      ctx.strokeStyle = "#0b2f66"; ctx.lineWidth = 2; ctx.stroke();
      ctx.beginPath(); ctx.moveTo(r[0], r[1]); ctx.lineTo(r[0] + 1.9 * R * Math.cos(f.h), r[1] - 1.9 * R * Math.sin(f.h));
      ctx.strokeStyle = "#0b2f66"; ctx.lineWidth = 4; ctx.stroke();
      ctx.restore();
    }
    return { draw: draw };
  }
  return { make: make };
})();

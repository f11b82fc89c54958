// Drawing the 10 m x 9 m field on a canvas (shared by live.js and replay.js).
// A frame: {x, y, h (heading rad), g: [[[x, y], ...], ...] group spaces, p: [[id, x, y, vx, vy], ...] people}.
"use strict";
window.CrowdField = (function () {
  function make(canvas) {
    var W = parseFloat(canvas.dataset.fieldW), H = parseFloat(canvas.dataset.fieldH);
    var ctx = canvas.getContext("2d"), pad = 20;
    var s = Math.min((canvas.width - 2 * pad) / W, (canvas.height - 2 * pad) / H);
    function px(x, y) { return [pad + x * s, canvas.height - pad - y * s]; }
    function grid() {
      ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, canvas.width, canvas.height);
      ctx.strokeStyle = "#e3e7ec"; ctx.lineWidth = 1; ctx.font = "12px system-ui"; ctx.fillStyle = "#5b6572";
      for (var i = 0; i <= W; i++) { var a = px(i, 0), b = px(i, H); ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke(); ctx.fillText(i, a[0] + 2, a[1] + 14 > canvas.height ? a[1] - 2 : a[1] + 14); }
      for (var j = 0; j <= H; j++) { var c = px(0, j), d = px(W, j); ctx.beginPath(); ctx.moveTo(c[0], c[1]); ctx.lineTo(d[0], d[1]); ctx.stroke(); }
      ctx.strokeStyle = "#1d232b"; ctx.lineWidth = 2; var o = px(0, H); ctx.strokeRect(o[0], o[1], W * s, H * s);
    }
    function draw(path, f) {
      grid();
      if (!f) return;
      (f.g || []).forEach(function (poly) {
        if (!poly.length) return;
        ctx.beginPath(); poly.forEach(function (q, k) { var p = px(q[0], q[1]); if (k) ctx.lineTo(p[0], p[1]); else ctx.moveTo(p[0], p[1]); });
        ctx.closePath(); ctx.fillStyle = "rgba(240,160,64,0.25)"; ctx.fill(); ctx.strokeStyle = "#d98a20"; ctx.lineWidth = 2; ctx.stroke();
      });
      (f.p || []).forEach(function (q) {
        var p = px(q[1], q[2]); ctx.beginPath(); ctx.arc(p[0], p[1], 0.25 * s, 0, 2 * Math.PI);
        ctx.fillStyle = "#a32020"; ctx.fill();
        var e = px(q[1] + q[3] * 0.5, q[2] + q[4] * 0.5); ctx.beginPath(); ctx.moveTo(p[0], p[1]); ctx.lineTo(e[0], e[1]); ctx.strokeStyle = "#a32020"; ctx.lineWidth = 2; ctx.stroke();
      });
      if (path.length > 1) {
        ctx.beginPath(); path.forEach(function (q, k) { var p = px(q[0], q[1]); if (k) ctx.lineTo(p[0], p[1]); else ctx.moveTo(p[0], p[1]); });
        ctx.strokeStyle = "rgba(31,95,191,0.6)"; ctx.lineWidth = 3; ctx.stroke();
      }
      var r = px(f.x, f.y), R = 0.3 * s;
      ctx.beginPath(); ctx.arc(r[0], r[1], R, 0, 2 * Math.PI); ctx.fillStyle = "#1f5fbf"; ctx.fill();
      ctx.beginPath(); ctx.moveTo(r[0], r[1]); ctx.lineTo(r[0] + 1.8 * R * Math.cos(f.h), r[1] - 1.8 * R * Math.sin(f.h));
      ctx.strokeStyle = "#fff"; ctx.lineWidth = 3; ctx.stroke();
    }
    return { draw: draw };
  }
  return { make: make };
})();

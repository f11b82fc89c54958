// Console live progress: replace #live-progress with the server's fresh partial every few
// seconds. Without JS the page still carries a <noscript> meta refresh.
(function () {
  "use strict";
  const box = document.getElementById("live-progress");
  if (!box || !box.dataset.src) return;
  const every = Number(box.dataset.everyMs || 3000);
  async function tick() {
    try {
      const res = await fetch(box.dataset.src, { headers: { "Accept": "text/html" },
                                                  credentials: "same-origin" });
      if (res.ok) box.innerHTML = await res.text();
    } catch (e) { /* offline: keep the last view */ }
  }
  setInterval(tick, every);
})();

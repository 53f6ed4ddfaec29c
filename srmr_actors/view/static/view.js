// srmr view: draws the lattice, the reward curve and the agreement disagreement, live (server-sent
// events) or from a trace (one episode at a time, with a slider). Everything it needs is served by
// srmr view itself; it loads nothing from elsewhere.
(function () {
  "use strict";
  var SVG = "http://www.w3.org/2000/svg";
  var palette = [];
  var rewards = [];          // [episode, reward] pairs
  var bounds = null;         // lattice view [xmin, xmax, ymin, ymax], widened as the robot moves

  function $(id) { return document.getElementById(id); }
  function el(name, attrs, parent) {
    var e = document.createElementNS(SVG, name);
    for (var k in attrs) e.setAttribute(k, attrs[k]);
    if (parent) parent.appendChild(e);
    return e;
  }
  function color(i) {
    var c = palette[i % palette.length] || [31, 119, 180];
    return "rgb(" + c[0] + "," + c[1] + "," + c[2] + ")";
  }

  function drawLattice(pos, terrain) {
    var svg = $("lattice");
    var cells = pos.concat(terrain);
    if (!cells.length) return;
    var xs = cells.map(function (c) { return c[0]; }), ys = cells.map(function (c) { return c[1]; });
    var lo = Math.min.apply(null, xs) - 1, hi = Math.max.apply(null, xs) + 1;
    var top = Math.max(Math.max.apply(null, ys) + 1, 3);
    // the view moves only when the robot leaves it, so that a walking robot is seen to walk
    if (!bounds || lo < bounds[0] || hi > bounds[1] || top > bounds[3]) bounds = [lo - 2, hi + 4, -1, top + 1];
    var w = bounds[1] - bounds[0] + 1, h = bounds[3] - bounds[2] + 1;
    svg.setAttribute("viewBox", "0 0 " + w + " " + h);
    while (svg.firstChild) svg.removeChild(svg.firstChild);
    function sx(x) { return x - bounds[0]; }
    function sy(y) { return bounds[3] - y; }
    for (var gx = 0; gx <= w; gx++) el("line", {x1: gx, y1: 0, x2: gx, y2: sy(0) + 1, "class": "grid"}, svg);
    for (var gy = 0; gy <= sy(0) + 1; gy++) el("line", {x1: 0, y1: gy, x2: w, y2: gy, "class": "grid"}, svg);
    el("rect", {x: 0, y: sy(-1), width: w, height: h - sy(-1), "class": "ground"}, svg);
    terrain.forEach(function (c) {
      el("rect", {x: sx(c[0]), y: sy(c[1]), width: 1, height: 1, "class": "terrain"}, svg);
    });
    pos.forEach(function (c, i) {
      el("rect", {x: sx(c[0]) + 0.03, y: sy(c[1]) + 0.03, width: 0.94, height: 0.94, fill: color(i),
                  "class": "module", "data-id": i}, svg);
    });
    $("modules").textContent = String(pos.length);
  }

  function plot(svg, xs, ys, opts) {
    while (svg.firstChild) svg.removeChild(svg.firstChild);
    var W = 400, H = 160, L = 44, R = 8, T = 8, B = 22;
    if (!xs.length) return;
    var vals = opts.log ? ys.map(function (y) { return Math.log10(Math.max(y, 1e-16)); }) : ys;
    var x0 = Math.min.apply(null, xs), x1 = Math.max.apply(null, xs);
    var y0 = Math.min.apply(null, vals), y1 = Math.max.apply(null, vals);
    if (x1 === x0) x1 = x0 + 1;
    if (y1 === y0) { y1 += 0.5; y0 -= 0.5; }
    function px(x) { return L + (x - x0) / (x1 - x0) * (W - L - R); }
    function py(y) { return T + (y1 - y) / (y1 - y0) * (H - T - B); }
    el("line", {x1: L, y1: H - B, x2: W - R, y2: H - B, "class": "axis"}, svg);
    el("line", {x1: L, y1: T, x2: L, y2: H - B, "class": "axis"}, svg);
    var fmt = function (v) { return opts.log ? Math.pow(10, v).toExponential(1) : v.toFixed(2); };
    el("text", {x: 2, y: T + 8, "class": "label"}, svg).textContent = fmt(y1);
    el("text", {x: 2, y: H - B, "class": "label"}, svg).textContent = fmt(y0);
    el("text", {x: L, y: H - 6, "class": "label"}, svg).textContent = opts.xlabel + " " + x0;
    var end = el("text", {x: W - R, y: H - 6, "class": "label", "text-anchor": "end"}, svg);
    end.textContent = String(x1);
    var pts = xs.map(function (x, i) { return px(x).toFixed(1) + "," + py(vals[i]).toFixed(1); });
    el("polyline", {points: pts.join(" "), "class": "curve"}, svg);
  }

  function drawRewards() {
    plot($("rewards"), rewards.map(function (r) { return r[0]; }), rewards.map(function (r) { return r[1]; }),
         {xlabel: "episode"});
    $("reward-count").textContent = String(rewards.length);
  }

  function drawAgreement(a) {
    $("agree-episode").textContent = a.episode ? String(a.episode) : "– (none yet)";
    plot($("agreement"), a.rounds, a.disagreement, {log: true, xlabel: "round"});
  }

  function live() {
    $("source").textContent = "(live)";
    var events = new EventSource("/api/events");
    events.onmessage = function (msg) {
      var s = JSON.parse(msg.data);
      $("source").textContent = "(live, run " + s.run + ")";
      $("status").textContent = s.status + "; " + s.frames + " frames received";
      $("status").classList.toggle("ended", s.ended);
      if (s.episode) {
        $("episode").textContent = String(s.episode);
        $("t").textContent = String(s.t);
      }
      if (s.pos.length) drawLattice(s.pos, s.terrain);
      if (s.rewards.length) {
        rewards = rewards.concat(s.rewards);
        drawRewards();
      }
      drawAgreement(s.agreement);
    };
    events.onerror = function () {
      $("status").textContent = "the view server is gone (the run has ended?); the last state stays shown";
      events.close();
    };
  }

  function trace() {
    var frames = [], timer = null, terrain = [];
    var slider = $("slider"), select = $("episode-select"), button = $("play");
    function show(t) {
      slider.value = String(t);
      $("t").textContent = String(t);
      drawLattice(frames[t], terrain);
    }
    function load(e) {
      fetch("/api/trace/episode/" + e).then(function (r) { return r.json(); }).then(function (ep) {
        frames = ep.frames;
        bounds = null;
        slider.max = String(frames.length - 1);
        $("episode").textContent = String(ep.episode);
        drawAgreement(ep.agreement);
        show(0);
      });
    }
    function pause() { if (timer !== null) clearInterval(timer); timer = null; button.textContent = "Play"; }
    button.addEventListener("click", function () {
      if (timer !== null) { pause(); return; }
      button.textContent = "Pause";
      timer = setInterval(function () { show((Number(slider.value) + 1) % frames.length); }, 125);
    });
    slider.addEventListener("input", function () { pause(); show(Number(slider.value)); });
    select.addEventListener("change", function () { pause(); load(Number(select.value)); });
    fetch("/api/trace").then(function (r) { return r.json(); }).then(function (s) {
      $("source").textContent = "(trace " + s.file + ", run " + s.run + ")";
      $("status").textContent = s.episodes.length + " episodes" + (s.complete ? "" : "; the trace is incomplete");
      $("trace-controls").hidden = false;
      terrain = s.terrain;
      rewards = s.rewards;
      drawRewards();
      s.episodes.forEach(function (e) {
        var o = document.createElement("option");
        o.value = String(e);
        o.textContent = String(e);
        select.appendChild(o);
      });
      select.value = String(s.episodes[s.episodes.length - 1]);
      load(Number(select.value));
    });
  }

  fetch("/api/mode").then(function (r) { return r.json(); }).then(function (m) {
    palette = m.palette;
    if (m.mode === "live") live(); else trace();
  });
})();

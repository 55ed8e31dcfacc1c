/*
 * bt_insert tick-log viewer: rebuilds every tick of a ticks.jsonl (keyframes plus deltas),
 * draws the selected tick with py_trees_js, and shows a timeline, the blackboard and the
 * annotated overview. In live mode the lines arrive as Server-Sent Events.
 *
 * window.btViewer is the page's state and API (the test suite drives it):
 *   snapshots: rebuilt snapshots, one per log line;  index: the one shown;
 *   show(index), showTick(tick), following (true while the newest line is shown);
 *   drawn: the collapsed view drawn ({shown, collapsed}, see collapseTree);
 *   choices: behaviour id -> open (true) or closed (false), the reader's clicks;
 *   toggle(id), defaultView(), reset(); autoView (true while the page places the view).
 *
 * The tree is drawn collapsed: only the composites ticked on the shown tick are open,
 * every other subtree is its root alone, in its status. A click on a composite opens or
 * closes it, and that choice holds for every tick until reset. The default view is at a
 * scale where labels stay legible (LEGIBLE_SCALE) and shows the running branch; wheel
 * and drag zoom and pan anywhere on the canvas, over nodes too.
 *
 * A run streams lines faster than py_trees_js can draw them (a draw takes a tenth of a
 * second or more), so streamed lines are queued and applied together once per animation
 * frame, with one draw of the newest: the page keeps up however fast the run goes.
 */
(function () {
  "use strict";

  var PER_TICK = ["timestamp", "tick", "time_s", "changed", "blackboard_changed", "activity"];
  var PER_TICK_DEFAULTS = { changed: false, blackboard_changed: [], activity: [] };
  var STATUS_COLOURS = {
    SUCCESS: "#5cb85c", FAILURE: "#d9534f", RUNNING: "#5bc0de", INVALID: "#777777"
  };

  var LEGIBLE_SCALE = 0.9;  // py_trees_js draws names at 14 px times the scale: 12.6 px
  var MAX_SCALE = 1.0, ZOOM_LIMITS = [0.1, 4.0], ZOOM_PER_PIXEL = 0.0015;
  var PAD = 24, DRAG_PX = 4, LINE_PX = 16;
  var LINK_ROUTE = { step: 10, padding: 10, startDirections: ["right"], endDirections: ["left"] };

  function copyOf(value) { return JSON.parse(JSON.stringify(value)); }

  // A map keyed by log strings: no key (a hostile "constructor", "__proto__") is inherited.
  function table() { return Object.create(null); }

  // The JavaScript twin of bt_insert.status.collapse.collapse_tree: a composite is open
  // if the reader chose so, else if it was ticked on this tick. Also returns each shown
  // behaviour's depth and parent, which place the default view.
  function collapseTree(snap, choices) {
    var visited = table(), shown = [], collapsed = table(), depth = table(), parent = table();
    (snap.visited_path || []).forEach(function (id) { visited[id] = true; });
    function size(id) {
      return snap.behaviours[id].children.reduce(function (n, c) { return n + 1 + size(c); }, 0);
    }
    function visit(id, level, from) {
      shown.push(id);
      depth[id] = level;
      parent[id] = from;
      var children = snap.behaviours[id].children;
      if (!children.length) { return; }
      var open = id in choices ? choices[id] : !!visited[id];
      if (open) {
        children.forEach(function (child) { visit(child, level + 1, id); });
      } else {
        collapsed[id] = size(id);
      }
    }
    visit(snap.root, 0, null);
    return { shown: shown, collapsed: collapsed, depth: depth, parent: parent };
  }

  // The snapshot as drawn: the shown behaviours only, a collapsed one without children
  // and with the count it hides and its status as its details line.
  function collapsedSnapshot(snap, view) {
    var behaviours = {};
    view.shown.forEach(function (id) {
      var node = Object.assign({}, snap.behaviours[id]);
      if (id in view.collapsed) {
        node.children = [];
        node.details = "+" + view.collapsed[id] + " collapsed, " + node.status;
      }
      behaviours[id] = node;
    });
    return Object.assign({}, snap, { behaviours: behaviours });
  }

  // The JavaScript twin of bt_insert.status.ticklog.apply_delta.
  function applyDelta(previous, delta) {
    var behaviours = {};
    Object.keys(previous.behaviours).forEach(function (id) {
      behaviours[id] = Object.assign({}, previous.behaviours[id]);
    });
    (delta.removed || []).forEach(function (id) { delete behaviours[id]; });
    var changed = delta.behaviours || {};
    Object.keys(changed).forEach(function (id) {
      var fields = Object.assign({}, changed[id]);
      if ("data" in fields) {
        fields.data = Object.assign({}, behaviours[id].data, fields.data);
      }
      Object.assign(behaviours[id], fields);
    });
    Object.assign(behaviours, delta.replaced || {});
    var data = Object.assign({}, previous.blackboard.data);
    (delta.blackboard_unset || []).forEach(function (key) { delete data[key]; });
    Object.assign(data, delta.blackboard_data || {});
    var snap = {};
    Object.keys(previous).forEach(function (name) {
      if (PER_TICK.indexOf(name) < 0) { snap[name] = previous[name]; }
    });
    PER_TICK.forEach(function (name) {
      snap[name] = name in delta ? delta[name] : copyOf(PER_TICK_DEFAULTS[name]);
    });
    snap.root = "root" in delta ? delta.root : previous.root;
    snap.behaviours = behaviours;
    snap.visited_path = "visited_path" in delta ? delta.visited_path : previous.visited_path;
    snap.blackboard = {
      behaviours: "blackboard_behaviours" in delta
        ? delta.blackboard_behaviours : previous.blackboard.behaviours,
      data: data
    };
    return snap;
  }

  function escapeHtml(text) {
    return String(text).replace(/[&<>"']/g, function (c) {
      return { "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c];
    });
  }

  // An object with its keys and (string) values escaped; nested objects likewise.
  function escapeObject(object) {
    var escaped = {};
    Object.keys(object || {}).forEach(function (key) {
      var value = object[key];
      escaped[escapeHtml(key)] = value !== null && typeof value === "object"
        ? escapeObject(value) : escapeHtml(value);
    });
    return escaped;
  }

  var COLOUR = /^#[0-9A-Fa-f]{6}([0-9A-Fa-f]{2})?$/;
  var ACTIVITY_COLOUR = /^color:\s*[a-z]+;?$/;

  // An activity item is markup (coloured spans, written by bt_insert.status.snapshot):
  // parsed inertly, only its text and those spans are kept.
  function safeActivity(item) {
    var body = new DOMParser().parseFromString(String(item), "text/html").body;
    function rebuild(node) {
      if (node.nodeType === Node.TEXT_NODE) { return escapeHtml(node.textContent); }
      var inner = Array.prototype.map.call(node.childNodes, rebuild).join("");
      var style = node.nodeName === "SPAN" ? (node.getAttribute("style") || "").trim() : "";
      return ACTIVITY_COLOUR.test(style) ? "<span style='" + style + "'>" + inner + "</span>" : inner;
    }
    return Array.prototype.map.call(body.childNodes, rebuild).join("");
  }

  // py_trees_js writes ids, names, statuses, details, data keys and values, activity
  // items and blackboard keys and values into innerHTML: it gets escaped copies only.
  // Escaping is one-to-one, so ids stay consistent between nodes, children and paths.
  function forCanvas(snap) {
    var board = snap.blackboard || {};
    var tree = {
      timestamp: snap.time_s,
      visited_path: (snap.visited_path || []).map(escapeHtml),
      activity: (snap.activity || []).map(safeActivity),
      changed: snap.changed ? "true" : "false",
      behaviours: {},
      blackboard: { behaviours: escapeObject(board.behaviours), data: escapeObject(board.data) }
    };
    Object.keys(snap.behaviours).forEach(function (id) {
      var node = snap.behaviours[id];
      tree.behaviours[escapeHtml(id)] = {
        id: escapeHtml(node.id), status: escapeHtml(node.status), name: escapeHtml(node.name),
        colour: COLOUR.test(node.colour) ? node.colour : undefined,
        children: node.children.map(escapeHtml), details: escapeHtml(node.details || ""),
        data: escapeObject(node.data)
      };
    });
    return tree;
  }

  var viewer = {
    snapshots: [], index: -1, following: true, finished: false, live: false,
    graph: null, paper: null, drawn: null, choices: table(), autoView: true, anchor: null
  };
  window.btViewer = viewer;

  // The drawn element of a behaviour (py_trees_js keeps the escaped id).
  function elementOf(id) {
    var key = escapeHtml(id);
    return viewer.graph.getElements().filter(function (el) {
      return el.get("behaviour_id") === key;
    })[0];
  }

  function setView(scale, tx, ty) {
    var paper = viewer.paper, now = paper.translate();
    if (paper.scale().sx !== scale) { paper.scale(scale, scale); }
    if (now.tx !== tx || now.ty !== ty) { paper.translate(tx, ty); }
  }

  // The screen band the default view may use: py_trees_js' activity and blackboard
  // views sit over the bottom of the canvas.
  function freeBand() {
    var size = viewer.paper.getComputedSize(), covered = 0;
    ["activity_view", "blackboard_view"].forEach(function (id) {
      var panel = document.getElementById(id);
      if (panel) { covered = Math.max(covered, panel.offsetHeight + 8); }
    });
    var bottom = Math.max(size.height / 2, size.height - Math.max(PAD, covered));
    return { width: size.width, top: PAD, bottom: bottom };
  }

  // One axis of the default view: the whole graph centred if it fits in [lo, hi], else
  // the focus in view (at the end of the band or centred), the graph's edges no further
  // in than the band's.
  function place(start, length, focusStart, focusLength, lo, hi, scale, toEnd) {
    if (length * scale <= hi - lo) { return (lo + hi - length * scale) / 2 - start * scale; }
    var t = toEnd ? hi - (focusStart + focusLength) * scale
      : (lo + hi) / 2 - (focusStart + focusLength / 2) * scale;
    return Math.min(lo - start * scale, Math.max(hi - (start + length) * scale, t));
  }

  // The running branch's tip: the deepest shown behaviour ticked on this tick, a running
  // one first (a finished sibling branch may have been ticked too), with its shown
  // siblings for context (the tip alone if they are too tall to show).
  function focusBox(snap, view, scale, band) {
    var tip = null;
    function rank(id) {
      return view.depth[id] + (snap.behaviours[id].status === "RUNNING" ? 1000 : 0);
    }
    (snap.visited_path || []).forEach(function (id) {
      if (id in view.depth && (tip === null || rank(id) > rank(tip))) { tip = id; }
    });
    if (tip === null) { tip = snap.root; }
    var from = view.parent[tip];
    var group = from === null ? [tip] : view.shown.filter(function (id) {
      return view.parent[id] === from;
    });
    var box = viewer.graph.getCellsBBox(group.map(elementOf).filter(Boolean));
    var own = elementOf(tip).getBBox();
    return box && box.height * scale <= band.bottom - band.top ? box : own;
  }

  // The default view: as large as fits, between LEGIBLE_SCALE and MAX_SCALE, on the
  // running branch.
  function placeDefault(snap, view) {
    var graph = viewer.graph, box = graph.getCellsBBox(graph.getElements());
    if (!box) { return; }
    var band = freeBand();
    var fit = Math.min((band.width - 2 * PAD) / box.width, (band.bottom - band.top) / box.height);
    var scale = Math.max(LEGIBLE_SCALE, Math.min(MAX_SCALE, fit));
    var focus = focusBox(snap, view, scale, band);
    setView(
      scale,
      place(box.x, box.width, focus.x, focus.width, PAD, band.width - PAD, scale, true),
      place(box.y, box.height, focus.y, focus.height, band.top, band.bottom, scale, false)
    );
  }

  // Where a behaviour's element is on the screen, to keep it there across a new layout.
  function screenAnchor(id) {
    var el = id === null ? null : elementOf(id);
    if (!el) { return null; }
    var p = el.position(), s = viewer.paper.scale().sx, t = viewer.paper.translate();
    return { id: id, x: p.x * s + t.tx, y: p.y * s + t.ty };
  }

  function draw(snap) {
    var paper = viewer.paper, graph = viewer.graph;
    var view = collapseTree(snap, viewer.choices);
    var anchor = viewer.autoView ? null : screenAnchor(viewer.anchor || snap.root);
    paper.freeze();
    var tree = forCanvas(collapsedSnapshot(snap, view));
    var added = py_trees.canvas.update_graph({ graph: graph, tree: tree }) || [];
    if (added.length) {
      // Left to right: an executive's tree is shallow and wide, so leaves stack vertically.
      joint.layout.DirectedGraph.layout(graph, {
        marginX: 50, marginY: 50, nodeSep: 14, rankSep: 60, edgeSep: 40, rankDir: "LR"
      });
      added.forEach(function (cell) {
        // py_trees_js routes links for its top-down layout: leave right, enter left here.
        if (cell.isLink()) { cell.router("manhattan", LINK_ROUTE); }
        var cellView = paper.findViewByModel(cell);
        if (cellView && cellView.updateBox) {
          cellView.listenTo(paper, "translate", cellView.updateBox);
          cellView.listenTo(paper, "scale", cellView.updateBox);
        }
      });
      paper.updateViews();
    }
    var folded = table();
    Object.keys(view.collapsed).forEach(function (id) { folded[escapeHtml(id)] = true; });
    graph.getElements().forEach(function (el) {
      var mark = folded[el.get("behaviour_id")] ? "visible" : "hidden";
      if (el.attr("collapse/visibility") !== mark) { el.attr("collapse/visibility", mark); }
    });
    viewer.drawn = { shown: view.shown, collapsed: view.collapsed };
    if (viewer.autoView) {
      placeDefault(snap, view);
    } else if (anchor) {
      var moved = screenAnchor(anchor.id), t = paper.translate();
      if (moved) {
        setView(paper.scale().sx, t.tx + anchor.x - moved.x, t.ty + anchor.y - moved.y);
      }
    }
    paper.unfreeze();
  }

  function rootStatus(snap) { return snap.behaviours[snap.root].status; }

  function timeOf(snap) { return typeof snap.time_s === "number" ? snap.time_s : 0; }

  function runningLeaf(snap) {
    var found = null;
    Object.keys(snap.behaviours).forEach(function (id) {
      var node = snap.behaviours[id];
      if (node.status === "RUNNING" && node.children.length === 0 &&
          String((node.data || {}).Class || node.name).indexOf("ForceGuard") < 0 &&
          node.name !== "Force Guard") { found = node; }
    });
    return found;
  }

  function showBlackboard(snap) {
    var data = (snap.blackboard || {}).data || {};
    var rows = Object.keys(data).sort().map(function (key) {
      var changed = (snap.blackboard_changed || []).indexOf(key) >= 0;
      return "<tr class='" + (changed ? "changed" : "") + "' data-key='" + escapeHtml(key) +
        "'><td>" + escapeHtml(key) + "</td><td>" + escapeHtml(data[key]) + "</td></tr>";
    });
    document.getElementById("bt-blackboard").innerHTML =
      rows.length ? "<table>" + rows.join("") + "</table>" : "<i>empty</i>";
  }

  function showHeader(snap) {
    var leaf = runningLeaf(snap);
    document.getElementById("bt-tick").textContent = "tick " + snap.tick;
    document.getElementById("bt-time").textContent = timeOf(snap).toFixed(3) + " s";
    var status = document.getElementById("bt-status");
    status.textContent = rootStatus(snap);
    status.style.background = STATUS_COLOURS[rootStatus(snap)];
    document.getElementById("bt-phase").textContent =
      leaf ? leaf.name + ": " + ((leaf.data || {}).Feedback || "") : "";
    document.getElementById("bt-slider").value = viewer.index;
  }

  function markTimeline() {
    var markers = document.getElementById("bt-markers").children;
    for (var i = 0; i < markers.length; i++) {
      markers[i].classList.toggle("selected", i === viewer.index);
    }
  }

  function layoutTimeline() {
    var snaps = viewer.snapshots, box = document.getElementById("bt-markers");
    if (!snaps.length) { return; }
    var t0 = timeOf(snaps[0]), t1 = timeOf(snaps[snaps.length - 1]), span = t1 - t0 || 1;
    while (box.children.length < snaps.length) {
      var marker = document.createElement("div");
      marker.className = "bt-marker";
      marker.dataset.index = box.children.length;
      marker.addEventListener("click", function (event) {
        viewer.show(parseInt(event.currentTarget.dataset.index, 10));
      });
      box.appendChild(marker);
    }
    for (var i = 0; i < snaps.length; i++) {
      var m = box.children[i];
      m.style.left = (100 * (timeOf(snaps[i]) - t0) / span) + "%";
      m.style.background = STATUS_COLOURS[rootStatus(snaps[i])];
      m.classList.toggle("significant", !!snaps[i].changed);
      m.title = "tick " + snaps[i].tick + " (" + timeOf(snaps[i]).toFixed(2) + " s)";
      m.dataset.tick = snaps[i].tick;
    }
    var slider = document.getElementById("bt-slider");
    slider.max = snaps.length - 1;
    document.getElementById("bt-span").textContent =
      snaps.length + " logged ticks, " + snaps[0].tick + " to " + snaps[snaps.length - 1].tick;
  }

  viewer.show = function (index) {
    if (index < 0 || index >= viewer.snapshots.length) { return; }
    viewer.index = index;
    viewer.following = index === viewer.snapshots.length - 1;
    var snap = viewer.snapshots[index];
    draw(snap);
    showHeader(snap);
    showBlackboard(snap);
    markTimeline();
  };

  // The tick in force at ``tick``: the last logged line at or before it.
  viewer.showTick = function (tick) {
    var chosen = -1;
    viewer.snapshots.forEach(function (snap, i) { if (snap.tick <= tick) { chosen = i; } });
    viewer.show(chosen);
    return chosen;
  };

  function append(record) {
    var snaps = viewer.snapshots;
    snaps.push(record.delta ? applyDelta(snaps[snaps.length - 1], record) : record);
  }

  var queued = [], frameRequested = false;

  // Applies every queued line, then lays out and draws once.
  function flush() {
    frameRequested = false;
    if (!queued.length) { return; }
    var records = queued, follow = viewer.following;
    queued = [];
    records.forEach(append);
    layoutTimeline();
    if (follow) { viewer.show(viewer.snapshots.length - 1); }
  }

  // Queues a streamed line; it is applied at the next animation frame.
  viewer.add = function (record) {
    queued.push(record);
    if (!frameRequested) {
      frameRequested = true;
      window.requestAnimationFrame(flush);
    }
  };

  function redraw() {
    if (viewer.index >= 0) { draw(viewer.snapshots[viewer.index]); }
  }

  // Opens a collapsed composite or collapses an open one, for every tick from now on;
  // the view stays put, the clicked behaviour where it was on the screen.
  viewer.toggle = function (id) {
    if (!viewer.drawn || viewer.drawn.shown.indexOf(id) < 0) { return; }
    var snap = viewer.snapshots[viewer.index];
    if (!snap.behaviours[id].children.length) { return; }
    viewer.choices[id] = id in viewer.drawn.collapsed;
    viewer.anchor = id;
    viewer.autoView = false;
    redraw();
  };

  // Back to the page's own placement: legible, on the running branch.
  viewer.defaultView = function () {
    viewer.autoView = true;
    viewer.anchor = null;
    redraw();
  };

  // The page as it opened: no choices, the default view.
  viewer.reset = function () {
    viewer.choices = table();
    viewer.defaultView();
  };

  function zoomAt(x, y, factor) {
    var paper = viewer.paper, s = paper.scale().sx, t = paper.translate();
    var scale = Math.min(ZOOM_LIMITS[1], Math.max(ZOOM_LIMITS[0], s * factor));
    viewer.autoView = false;
    setView(scale, x - (x - t.tx) * scale / s, y - (y - t.ty) * scale / s);
  }

  // py_trees_js' own panels over the canvas scroll when their text is longer than they are.
  function scrollingPanel(target) {
    var panel = target.closest ? target.closest("#activity_view, #blackboard_view") : null;
    return panel && panel.scrollHeight > panel.clientHeight ? panel : null;
  }

  function inPanel(target) {
    return !!(target.closest && target.closest("#activity_view, #blackboard_view"));
  }

  // The behaviour drawn under a point of the screen, if any.
  function behaviourAt(clientX, clientY) {
    var paper = viewer.paper, point = paper.clientToLocalPoint({ x: clientX, y: clientY });
    var raw = table();
    viewer.drawn.shown.forEach(function (id) { raw[escapeHtml(id)] = id; });
    var hits = paper.findViewsFromPoint(point).filter(function (view) {
      return view.model.get("type") === "trees.Node";
    });
    return hits.length ? raw[hits[0].model.get("behaviour_id")] : undefined;
  }

  // Zoom (wheel) and pan (drag) anywhere on the canvas, nodes included; a click without
  // a drag on a composite opens or collapses it; a double click on the background goes
  // back to the default view. These replace py_trees_js' background-only handlers.
  function bindNavigation() {
    var paper = viewer.paper, canvas = paper.el, drag = null;
    ["blank:mousewheel", "blank:pointerdown", "blank:pointermove", "blank:pointerup",
      "blank:pointerdblclick", "element:pointerdblclick", "element:pointerclick"
    ].forEach(function (name) { paper.off(name); });
    canvas.addEventListener("wheel", function (event) {
      if (scrollingPanel(event.target)) { return; }
      event.preventDefault();
      var box = canvas.getBoundingClientRect();
      var pixels = event.deltaY * (event.deltaMode === 1 ? LINE_PX : 1);
      zoomAt(event.clientX - box.left, event.clientY - box.top, Math.exp(-pixels * ZOOM_PER_PIXEL));
    }, { passive: false });
    canvas.addEventListener("pointerdown", function (event) {
      if (event.button !== 0 || inPanel(event.target)) { return; }
      var t = paper.translate();
      drag = { x: event.clientX, y: event.clientY, tx: t.tx, ty: t.ty, moved: false };
    });
    window.addEventListener("pointermove", function (event) {
      if (!drag) { return; }
      var dx = event.clientX - drag.x, dy = event.clientY - drag.y;
      if (!drag.moved && Math.abs(dx) < DRAG_PX && Math.abs(dy) < DRAG_PX) { return; }
      drag.moved = true;
      viewer.autoView = false;
      setView(paper.scale().sx, drag.tx + dx, drag.ty + dy);
    });
    window.addEventListener("pointerup", function (event) {
      if (!drag) { return; }
      var clicked = !drag.moved;
      drag = null;
      if (!clicked || !viewer.drawn) { return; }
      var id = behaviourAt(event.clientX, event.clientY);
      if (id !== undefined) { viewer.toggle(id); }
    });
    canvas.addEventListener("dblclick", function (event) {
      if (!inPanel(event.target) && viewer.drawn &&
          behaviourAt(event.clientX, event.clientY) === undefined) { viewer.defaultView(); }
    });
  }

  function setOverview(source) {
    var image = document.getElementById("bt-overview");
    image.src = source;
    image.style.display = "block";
    document.getElementById("bt-overview-missing").style.display = "none";
  }

  function connect() {
    var source = new EventSource("events");
    document.getElementById("bt-live").textContent = "live";
    source.onopen = function () { document.getElementById("bt-live").textContent = "live"; };
    source.onmessage = function (event) { viewer.add(JSON.parse(event.data)); };
    source.addEventListener("end", function (event) {
      source.close();
      flush();  // the lines before the end, even in a tab that draws no frames
      var end = JSON.parse(event.data);
      if (end.overview) { setOverview(end.overview); }
      viewer.finished = true;
      document.getElementById("bt-live").textContent = "run finished";
    });
    source.onerror = function () {
      if (!viewer.finished) { document.getElementById("bt-live").textContent = "reconnecting"; }
    };
  }

  function start() {
    viewer.graph = py_trees.canvas.create_graph();
    viewer.paper = py_trees.canvas.create_paper({ graph: viewer.graph });
    window.canvas_graph = viewer.graph;  // py_trees_js' handlers expect these globals
    window.canvas_paper = viewer.paper;
    bindNavigation();
    $(window).resize(function () {
      if (viewer.graph.get("splash")) {
        py_trees.canvas.on_window_resize(viewer.paper);
      } else if (viewer.autoView) {
        redraw();
      }
    });
    document.getElementById("bt-default-view").addEventListener("click", viewer.reset);
    document.getElementById("bt-slider").addEventListener("input", function (event) {
      viewer.show(parseInt(event.target.value, 10));
    });
    document.addEventListener("keydown", function (event) {
      if (event.key === "ArrowLeft") { viewer.show(viewer.index - 1); }
      if (event.key === "ArrowRight") { viewer.show(viewer.index + 1); }
    });
    var config = JSON.parse(document.getElementById("bt-config").textContent);
    viewer.live = config.live;
    if (config.overview) { setOverview(config.overview); }
    var records = JSON.parse(document.getElementById("bt-log").textContent);
    viewer.following = true;
    records.forEach(append);
    layoutTimeline();
    if (viewer.snapshots.length) { viewer.show(viewer.snapshots.length - 1); }
    if (config.live) { connect(); }
    viewer.ready = true;
  }

  $(start);
})();

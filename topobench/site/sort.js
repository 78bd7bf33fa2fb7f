/* topobench leaderboard site: sort a <table class="sortable"> by clicking a header.
 *
 * Numeric-aware: a cell's data-value (written by topobench.site) is its number;
 * data-value="" marks a missing value ("-"), which sorts last either way; a cell
 * without data-value sorts as text, digits compared as numbers ("hma2" < "hma10").
 * Ties keep the board's own order (each row's data-pos), so a sort is repeatable.
 * The first click sorts ascending, the next descending; aria-sort says which.
 */
"use strict";
(function () {
  function value(row, col) {
    var cell = row.cells[col];
    var v = cell.getAttribute("data-value");
    if (v === null) return { text: cell.textContent.trim() };
    if (v === "") return { missing: true };
    return { num: Number(v) };
  }

  function compare(a, b) {
    if (a.missing || b.missing) return 0; // handled by the caller: missing sorts last
    if (a.num !== undefined && b.num !== undefined) return a.num - b.num;
    var x = a.num !== undefined ? String(a.num) : a.text;
    var y = b.num !== undefined ? String(b.num) : b.text;
    return x.localeCompare(y, "en", { numeric: true, sensitivity: "base" });
  }

  function sortBy(table, col, th) {
    var body = table.tBodies[0];
    var dir = th.getAttribute("aria-sort") === "ascending" ? -1 : 1;
    var rows = Array.prototype.slice.call(body.rows);
    rows.sort(function (r, s) {
      var a = value(r, col), b = value(s, col);
      if (a.missing !== b.missing) return a.missing ? 1 : -1;
      var c = dir * compare(a, b);
      return c !== 0 ? c : Number(r.getAttribute("data-pos")) - Number(s.getAttribute("data-pos"));
    });
    rows.forEach(function (r) { body.appendChild(r); });
    Array.prototype.forEach.call(table.tHead.rows[0].cells, function (h) { h.setAttribute("aria-sort", "none"); });
    th.setAttribute("aria-sort", dir === 1 ? "ascending" : "descending");
  }

  Array.prototype.forEach.call(document.querySelectorAll("table.sortable"), function (table) {
    Array.prototype.forEach.call(table.tHead.rows[0].cells, function (th, col) {
      th.tabIndex = 0;
      th.setAttribute("aria-sort", "none");
      var go = function () { sortBy(table, col, th); };
      th.addEventListener("click", go);
      th.addEventListener("keydown", function (e) {
        if (e.key === "Enter" || e.key === " ") { e.preventDefault(); go(); }
      });
    });
  });
})();

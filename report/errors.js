// First script of a report: every JavaScript error of the page is written into #js-errors (shown, and
// counted in <html data-js-errors>), so a user sees it and the browser test (tests/integration/report_test.cpp) reads it.
(function () {
  var out = document.getElementById('js-errors');
  function record(text) {
    out.textContent += text + '\n';
    out.hidden = false;
    var root = document.documentElement;
    root.setAttribute('data-js-errors', String((Number(root.getAttribute('data-js-errors')) || 0) + 1));
  }
  window.addEventListener('error', function (e) {
    record('error: ' + e.message + ' (line ' + e.lineno + ', column ' + e.colno + ')');
  });
  window.addEventListener('unhandledrejection', function (e) { record('unhandled rejection: ' + e.reason); });
  var consoleError = console.error;
  console.error = function () {
    record('console.error: ' + Array.prototype.join.call(arguments, ' '));
    consoleError.apply(console, arguments);
  };
})();

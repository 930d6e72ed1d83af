// Drives headless Chromium for pipeline.client.browser with playwright-core (from npm, found by
// the Python side; its own browser downloads are never used: Chromium is the system one).
// Protocol: one JSON request per stdin line, one JSON reply per stdout line, in order.
//   {"op": "goto", "url", "width", "height", "ready"}  new page; waits for window[ready] (or window.harnessError)
//   {"op": "call", "fn", "arg"}                        returns await window.harness[fn](arg)
//   {"op": "screenshot", "path"}                       PNG of the page's viewport
//   {"op": "close"}
// Every reply carries "console": the page's console messages, page errors and failed requests since
// the previous reply, so the caller can assert a page ran clean.
import { createRequire } from 'module';
import readline from 'readline';

const [, , playwrightDir, chromiumPath, argsJson] = process.argv;
const { chromium } = createRequire(playwrightDir + '/')('playwright-core');
const browser = await chromium.launch({ executablePath: chromiumPath, args: JSON.parse(argsJson), headless: true });
let page = null;
let messages = [];

function watch(p) {
  p.on('console', (m) => messages.push({ type: m.type(), text: m.text() }));
  p.on('pageerror', (e) => messages.push({ type: 'pageerror', text: String(e && e.stack || e) }));
  p.on('requestfailed', (r) => messages.push({ type: 'requestfailed', text: `${r.url().slice(0, 200)}: ${r.failure() && r.failure().errorText}` }));
}

async function handle(req) {
  if (req.op === 'goto') {
    if (page) await page.close();
    page = await browser.newPage({ viewport: { width: req.width || 800, height: req.height || 600 } });
    watch(page);
    await page.goto(req.url);
    const ready = req.ready || 'harnessReady';
    await page.waitForFunction((k) => window[k] || window.harnessError, ready, { timeout: req.timeout_ms || 120000 });
    const err = await page.evaluate(() => window.harnessError || null);
    if (err) throw new Error(`page failed to start: ${err}`);
    return true;
  }
  if (req.op === 'call') return page.evaluate(([fn, arg]) => window.harness[fn](arg), [req.fn, req.arg ?? {}]);
  if (req.op === 'eval') return page.evaluate(req.expression);
  if (req.op === 'screenshot') { await page.screenshot({ path: req.path }); return req.path; }
  throw new Error(`unknown op ${req.op}`);
}

const rl = readline.createInterface({ input: process.stdin });
for await (const line of rl) {
  const req = JSON.parse(line);
  if (req.op === 'close') break;
  let reply;
  try {
    reply = { ok: true, result: await handle(req) };
  } catch (e) {
    reply = { ok: false, error: String(e && e.message || e) };
  }
  reply.console = messages;
  messages = [];
  process.stdout.write(JSON.stringify(reply) + '\n');
}
await browser.close();

// Opens one WebSocket per case with the `ws` library, as a browser page or a program would,
// with the case's Origin and Host headers, and prints the HTTP status each got (101: open).
// Usage: node origin_check.mjs ws://127.0.0.1:PORT '[{"origin":"http://evil.example"},{"host":"x:1"}]'
import WebSocket from "ws";

const [url, casesJson] = process.argv.slice(2);
const cases = JSON.parse(casesJson);
const out = [];
for (const c of cases) {
  out.push(
    await new Promise((resolve) => {
      const opts = { handshakeTimeout: 5000, headers: {} };
      if (c.origin !== undefined) opts.origin = c.origin;
      if (c.host !== undefined) opts.headers.Host = c.host;
      const ws = new WebSocket(url, ["foxglove.sdk.v1"], opts);
      ws.on("open", () => {
        ws.terminate();
        resolve({ ...c, status: 101 });
      });
      ws.on("unexpected-response", (req, res) => {
        resolve({ ...c, status: res.statusCode });
        req.destroy();
      });
      ws.on("error", (e) => resolve({ ...c, status: 0, error: String(e) }));
    }),
  );
}
console.log(JSON.stringify(out));

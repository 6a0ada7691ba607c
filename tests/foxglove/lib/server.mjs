// Static HTTP server on 127.0.0.1 for the harness page, node_modules assets and MCAP files.
// Answers HTTP Range requests (Foxglove's remote-file source reads MCAP files by ranges).
import fs from "node:fs";
import http from "node:http";
import path from "node:path";

const TYPES = {
  ".html": "text/html; charset=utf-8",
  ".js": "application/javascript; charset=utf-8",
  ".mjs": "application/javascript; charset=utf-8",
  ".json": "application/json; charset=utf-8",
  ".wasm": "application/wasm",
  ".png": "image/png",
  ".ttf": "font/ttf",
  ".css": "text/css; charset=utf-8",
  ".mcap": "application/octet-stream",
};

/**
 * routes: array of [urlPrefix, directoryOrFile]; a prefix ending in "/" (other than "/" itself)
 * maps to a directory, otherwise the path maps to one file. Returns { server, port, url, log }.
 */
export async function startServer(routes) {
  const log = [];
  const server = http.createServer((req, res) => {
    const url = new URL(req.url, "http://x");
    const p = decodeURIComponent(url.pathname);
    let file;
    for (const [prefix, target] of routes) {
      const isDir = prefix.length > 1 && prefix.endsWith("/");
      if (isDir ? p.startsWith(prefix) : p === prefix) {
        if (isDir) {
          const rel = p.slice(prefix.length);
          const resolved = path.resolve(target, rel);
          if (!resolved.startsWith(path.resolve(target) + path.sep)) break; // no escaping the root
          file = resolved;
        } else {
          file = target;
        }
        break;
      }
    }
    const entry = { method: req.method, path: p, range: req.headers.range, status: 0 };
    log.push(entry);
    const fail = (code) => {
      entry.status = code;
      res.writeHead(code, { "content-type": "text/plain" });
      res.end(`${code}\n`);
    };
    if (!file && p === "/favicon.ico") {
      entry.status = 204;
      res.writeHead(204);
      return res.end();
    }
    if (!file) return fail(404);
    let st;
    try {
      st = fs.statSync(file);
    } catch {
      return fail(404);
    }
    if (!st.isFile()) return fail(404);
    const headers = {
      "content-type": TYPES[path.extname(file)] ?? "application/octet-stream",
      "accept-ranges": "bytes",
      "cache-control": "no-store",
      "last-modified": st.mtime.toUTCString(),
      etag: `"${st.size}-${st.mtimeMs}"`,
      "access-control-allow-origin": "*",
      "access-control-expose-headers": "accept-ranges, content-range, content-length, etag, last-modified",
    };
    let start = 0;
    let end = st.size - 1;
    let status = 200;
    const range = req.headers.range;
    if (range) {
      const m = /^bytes=(\d*)-(\d*)$/.exec(range.trim());
      if (!m || (m[1] === "" && m[2] === "")) {
        entry.status = 416;
        res.writeHead(416, { ...headers, "content-range": `bytes */${st.size}` });
        return res.end();
      }
      if (m[1] === "") {
        start = Math.max(0, st.size - Number(m[2]));
      } else {
        start = Number(m[1]);
        if (m[2] !== "") end = Math.min(end, Number(m[2]));
      }
      if (start > end || start >= st.size) {
        entry.status = 416;
        res.writeHead(416, { ...headers, "content-range": `bytes */${st.size}` });
        return res.end();
      }
      status = 206;
      headers["content-range"] = `bytes ${start}-${end}/${st.size}`;
    }
    headers["content-length"] = String(end - start + 1);
    entry.status = status;
    res.writeHead(status, headers);
    if (req.method === "HEAD") return res.end();
    fs.createReadStream(file, { start, end }).pipe(res);
  });
  await new Promise((resolve) => server.listen(0, "127.0.0.1", resolve));
  const port = server.address().port;
  return { server, port, url: `http://127.0.0.1:${port}`, log };
}

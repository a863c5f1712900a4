// The daemon's REST API and its state stream, as the console uses them: same origin, JSON, the token if any.
//
// The token lives in sessionStorage only (this tab, until it closes). A 401 asks for it through `askToken`
// and retries once; a 403 is the observe token on a command, left to the caller to show.

const TOKEN_KEY = "hexapod.token";

export function token() {
  return sessionStorage.getItem(TOKEN_KEY);
}

export function setToken(value) {
  if (value) sessionStorage.setItem(TOKEN_KEY, value);
  else sessionStorage.removeItem(TOKEN_KEY);
}

function headers(extra) {
  const h = { Accept: "application/json", ...extra };
  const t = token();
  if (t) h.Authorization = `Bearer ${t}`;
  return h;
}

// askToken(reason) -> Promise<boolean>: true once a new token is stored; set by the page.
let askToken = async () => false;
export function onTokenNeeded(fn) {
  askToken = fn;
}

// One request; resolves to {status, body} (body parsed JSON or null), never rejects on an HTTP status.
export async function request(method, path, body) {
  for (let attempt = 0; ; attempt++) {
    const init = { method, headers: headers(body === undefined ? {} : { "Content-Type": "application/json" }) };
    // The API wants JSON on every POST, a bodiless one too when a browser sends it (service/api/security.py).
    if (method === "POST") {
      init.headers["Content-Type"] = "application/json";
      init.body = JSON.stringify(body === undefined ? {} : body);
    }
    let response;
    try {
      response = await fetch(path, init);
    } catch (err) {
      return { status: 0, body: { detail: { error: "unreachable_daemon", message: `no answer from the daemon (${err.message})` } } };
    }
    const text = await response.text();
    let parsed = null;
    try { parsed = text ? JSON.parse(text) : null; } catch { parsed = { detail: { error: "not_json", message: text } }; }
    if (response.status === 401 && attempt === 0 && await askToken(parsed?.detail?.message ?? "a token is needed")) continue;
    return { status: response.status, body: parsed };
  }
}

// The state stream (GET /v1/stream, server-sent events) read with fetch, so the token goes in the Authorization
// header (EventSource cannot send one). Reconnects with a growing delay; `stop()` ends it.
export function openStream({ onState, onEvent, onStatus }) {
  let controller = null;
  let stopped = false;
  let delay = 500;

  async function once() {
    controller = new AbortController();
    const response = await fetch("/v1/stream", { headers: headers({ Accept: "text/event-stream" }), signal: controller.signal });
    if (response.status === 401) {
      const detail = (await response.json()).detail;
      onStatus("token needed", false);
      if (await askToken(detail.message)) return;  // retry at once with it
      throw new Error(detail.message);
    }
    if (!response.ok) throw new Error(`stream refused: ${response.status} ${await response.text()}`);
    onStatus("live", true);
    delay = 500;
    const reader = response.body.pipeThrough(new TextDecoderStream()).getReader();
    let buffer = "";
    for (;;) {
      const { value, done } = await reader.read();
      if (done) break;
      buffer += value;
      let end;
      while ((end = buffer.indexOf("\n\n")) >= 0) {
        const block = buffer.slice(0, end);
        buffer = buffer.slice(end + 2);
        let kind = "message";
        let data = "";
        for (const line of block.split("\n")) {
          if (line.startsWith("event: ")) kind = line.slice(7);
          else if (line.startsWith("data: ")) data += line.slice(6);
        }
        if (!data) continue;  // a comment or the retry line
        const payload = JSON.parse(data);
        if (kind === "state") onState(payload);
        else if (kind === "event") onEvent(payload);
        else if (kind === "unavailable") onEvent({ kind: "unavailable", stamp: Date.now() / 1000, ...payload });
      }
    }
  }

  (async () => {
    while (!stopped) {
      try {
        await once();
        if (!stopped) onStatus("reconnecting", false);
      } catch (err) {
        if (stopped) break;
        onStatus(`reconnecting (${err.message})`, false);
      }
      await new Promise((resolve) => setTimeout(resolve, delay));
      delay = Math.min(delay * 2, 5000);
    }
  })();

  return {
    stop() {
      stopped = true;
      controller?.abort();
    },
    restart() {
      controller?.abort();  // the loop reconnects, with the current token
    },
  };
}

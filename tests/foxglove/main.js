// Mounts the Foxglove Studio App (from @foxglove/studio-base 1.48.0's prebuilt bundle) with
// in-memory app configuration and layout storage and a fixed layout.
//
// The data source comes from the page URL, exactly like a Foxglove deep link:
//   ?ds=remote-file&ds.url=http://127.0.0.1:PORT/data/x.mcap[&time=RFC3339]
//   ?ds=foxglove-websocket&ds.url=ws://127.0.0.1:PORT
// The layout JSON (Foxglove "export layout" format: configById/layout/globalVariables/...) is
// fetched from ?layout=URL, default /layout.json.
/* global React, ReactDOM */
(async function main() {
  const fg = window;
  const params = new URLSearchParams(window.location.search);
  const layoutUrl = params.get("layout") ?? "/layout.json";
  const LAYOUT_ID = "vinescan";

  const defaults = {
    timezone: "UTC",
    "time.format": "SEC",
    colorScheme: params.get("theme") ?? "light",
    language: "en",
    "telemetry.telemetryEnabled": false,
    "telemetry.crashReportingEnabled": false,
    "updates.enabled": false,
    hideSignInPrompt: true,
    launchPreference: "web",
    "ui.open-dialog-startup": false,
  };

  class MemoryAppConfiguration {
    constructor(values) {
      this.values = new Map(Object.entries(values));
      this.listeners = new Map();
    }
    get(key) {
      return this.values.get(key);
    }
    async set(key, value) {
      this.values.set(key, value);
      for (const cb of this.listeners.get(key) ?? []) cb(value);
    }
    addChangeListener(key, cb) {
      if (!this.listeners.has(key)) this.listeners.set(key, new Set());
      this.listeners.get(key).add(cb);
    }
    removeChangeListener(key, cb) {
      this.listeners.get(key)?.delete(cb);
    }
  }

  // ILayoutStorage kept in memory; namespaces are ignored (only the "local" one is used offline).
  class MemoryLayoutStorage {
    constructor(layouts) {
      this.layouts = new Map(layouts.map((l) => [l.id, l]));
    }
    async list(_namespace) {
      return [...this.layouts.values()];
    }
    async get(_namespace, id) {
      return this.layouts.get(id);
    }
    async put(_namespace, layout) {
      this.layouts.set(layout.id, layout);
      return layout;
    }
    async delete(_namespace, id) {
      this.layouts.delete(id);
    }
    async migrateUnnamespacedLayouts(_namespace) {}
    async importLayouts(_params) {}
  }

  // Subprotocol shim (?wsShim=1). Studio 1.48 offers only the WebSocket subprotocol
  // "foxglove.websocket.v1"; current Foxglove SDK servers (Rust `foxglove` crate, Python
  // foxglove-sdk, foxglove_bridge >= 3) accept only "foxglove.sdk.v1", which Foxglove describes
  // as the same protocol under a new name, and which current Foxglove apps offer. The player
  // opens its socket inside a Web Worker (WorkerSocketAdapter), so wrap Worker: offer both
  // names, and report the new one to the 1.48 client under the old name it checks for.
  window.__vinescanWs = { shim: params.get("wsShim") === "1", offered: undefined, negotiated: undefined };
  if (window.__vinescanWs.shim) {
    const OLD = "foxglove.websocket.v1";
    const NEW = "foxglove.sdk.v1";
    const NativeWorker = window.Worker;
    class ShimWorker extends NativeWorker {
      postMessage(msg, ...rest) {
        if (msg && msg.type === "open" && msg.data && Array.isArray(msg.data.protocols) && msg.data.protocols.includes(OLD)) {
          const protocols = msg.data.protocols.includes(NEW) ? msg.data.protocols : [...msg.data.protocols, NEW];
          window.__vinescanWs.offered = protocols;
          msg = { ...msg, data: { ...msg.data, protocols } };
        }
        return super.postMessage(msg, ...rest);
      }
      set onmessage(handler) {
        super.onmessage =
          typeof handler === "function"
            ? (ev) => {
                const d = ev.data;
                if (d && d.type === "open" && typeof d.protocol === "string") {
                  window.__vinescanWs.negotiated = d.protocol;
                  if (d.protocol === NEW) {
                    handler.call(this, new MessageEvent("message", { data: { ...d, protocol: OLD } }));
                    return;
                  }
                }
                handler.call(this, ev);
              }
            : handler;
      }
      get onmessage() {
        return super.onmessage;
      }
    }
    window.Worker = ShimWorker;
  }

  try {
    const layoutData = await (await fetch(layoutUrl)).json();
    const layout = {
      id: LAYOUT_ID,
      name: "vinescan",
      permission: "CREATOR_WRITE",
      baseline: { data: layoutData, savedAt: new Date().toISOString() },
      working: undefined,
      syncInfo: undefined,
    };
    // CurrentLayoutProvider restores the layout named in the user profile (localStorage).
    localStorage.setItem("studio.profile-data", JSON.stringify({ currentLayoutId: LAYOUT_ID }));

    fg.overwriteFetch();
    await fg.waitForFonts();
    await fg.initI18n();

    const dataSources = [
      new fg.RemoteDataSourceFactory(),
      new fg.FoxgloveWebSocketDataSourceFactory(),
      new fg.McapLocalDataSourceFactory(),
    ];
    const app = React.createElement(fg.App, {
      deepLinks: [window.location.href],
      dataSources,
      appConfiguration: new MemoryAppConfiguration(defaults),
      layoutStorage: new MemoryLayoutStorage([layout]),
      extensionLoaders: [],
      enableGlobalCss: true,
    });
    ReactDOM.render(app, document.getElementById("root"), () => {
      window.__vinescanMounted = Date.now();
    });
  } catch (err) {
    window.__vinescanMountError = String(err && err.stack ? err.stack : err);
    console.error("vinescan harness: mount failed", err);
  }
})();

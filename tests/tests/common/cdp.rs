//! Headless Chromium driven over the DevTools protocol (a WebSocket, `tungstenite`): the
//! browser test's fixture. [`Browser::launch`] starts the system's Chromium (Debian's
//! `chromium` package; `$SUBSWEEP_CHROMIUM` names another) with a throw-away profile, and
//! [`Page`] evaluates JavaScript in one tab, answering the page's `confirm()` dialogs as a
//! person clicking OK would.

use super::ChildGuard;
use serde_json::{Value, json};
use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// The browser: `$SUBSWEEP_CHROMIUM`, else the first of chromium, chromium-browser,
/// google-chrome on PATH; None when there is none.
pub fn chromium() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("SUBSWEEP_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    for name in ["chromium", "chromium-browser", "google-chrome"] {
        for dir in std::env::split_paths(&path) {
            let p = dir.join(name);
            if p.is_file() {
                return Some(p);
            }
        }
    }
    None
}

/// A running headless Chromium, killed when dropped.
pub struct Browser {
    _child: ChildGuard,
    _profile: tempfile::TempDir,
    ws: WebSocket<MaybeTlsStream<TcpStream>>,
    next_id: u64,
}

impl Browser {
    /// Starts `exe` headless with a `width`×`height` window and connects to it.
    pub fn launch(exe: &std::path::Path, width: u32, height: u32) -> Browser {
        let profile = tempfile::tempdir().unwrap();
        let mut child = ChildGuard(
            Command::new(exe)
                .args([
                    "--headless",
                    "--no-sandbox",
                    "--disable-gpu",
                    "--disable-dev-shm-usage",
                    "--no-first-run",
                    "--no-default-browser-check",
                    "--hide-scrollbars",
                    "--remote-debugging-port=0",
                    &format!("--window-size={width},{height}"),
                ])
                .arg(format!("--user-data-dir={}", profile.path().display()))
                .arg("about:blank")
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap_or_else(|e| panic!("{}: {e}", exe.display())),
        );
        // "DevTools listening on ws://127.0.0.1:PORT/devtools/browser/ID" on stderr.
        let mut err = BufReader::new(child.0.stderr.take().unwrap());
        let mut url = None;
        let mut said = String::new();
        for _ in 0..200 {
            let mut line = String::new();
            if err.read_line(&mut line).unwrap_or(0) == 0 {
                break;
            }
            if let Some(u) = line.trim().strip_prefix("DevTools listening on ") {
                url = Some(u.to_string());
                break;
            }
            said.push_str(&line);
        }
        let url = url.unwrap_or_else(|| panic!("Chromium gave no DevTools address:\n{said}"));
        // Keep draining its stderr, or it blocks once the pipe is full.
        std::thread::spawn(move || {
            let mut sink = String::new();
            while err.read_line(&mut sink).unwrap_or(0) > 0 {
                sink.clear();
            }
        });
        let (ws, _) = tungstenite::connect(url.as_str()).expect("DevTools WebSocket");
        Browser {
            _child: child,
            _profile: profile,
            ws,
            next_id: 1,
        }
    }

    /// Opens `url` in a new tab.
    pub fn open(&mut self, url: &str) -> Page<'_> {
        let t = self.call(None, "Target.createTarget", json!({"url": "about:blank"}));
        let target = t["targetId"].as_str().unwrap().to_string();
        let a = self.call(
            None,
            "Target.attachToTarget",
            json!({"targetId": target, "flatten": true}),
        );
        let session = a["sessionId"].as_str().unwrap().to_string();
        let mut page = Page {
            browser: self,
            session,
        };
        page.call("Page.enable", json!({}));
        page.call("Runtime.enable", json!({}));
        page.call("Page.navigate", json!({"url": url}));
        page
    }

    /// One command (in `session`, a tab, or the browser's own); its result. A
    /// `confirm()` the page opens meanwhile is accepted (OK), as a person would.
    fn call(&mut self, session: Option<&str>, method: &str, params: Value) -> Value {
        let id = self.next_id;
        self.next_id += 1;
        let mut msg = json!({"id": id, "method": method, "params": params});
        if let Some(s) = session {
            msg["sessionId"] = json!(s);
        }
        self.ws.send(Message::Text(msg.to_string())).unwrap();
        loop {
            let m = match self.ws.read().expect("DevTools WebSocket read") {
                Message::Text(t) => t,
                _ => continue,
            };
            let v: Value = serde_json::from_str(&m).unwrap();
            if v["id"].as_u64() == Some(id) {
                if let Some(e) = v.get("error") {
                    panic!("{method}: {e}");
                }
                return v["result"].clone();
            }
            if v["method"] == "Page.javascriptDialogOpening" {
                let hid = self.next_id;
                self.next_id += 1;
                let mut ok = json!({"id": hid, "method": "Page.handleJavaScriptDialog",
                    "params": {"accept": true}});
                if let Some(s) = v.get("sessionId") {
                    ok["sessionId"] = s.clone();
                }
                self.ws.send(Message::Text(ok.to_string())).unwrap();
            }
        }
    }
}

/// One tab.
pub struct Page<'a> {
    browser: &'a mut Browser,
    session: String,
}

impl Page<'_> {
    pub fn call(&mut self, method: &str, params: Value) -> Value {
        let s = self.session.clone();
        self.browser.call(Some(&s), method, params)
    }

    /// The value of a JavaScript expression (awaited when a promise).
    pub fn eval(&mut self, expr: &str) -> Value {
        let r = self.call(
            "Runtime.evaluate",
            json!({"expression": expr, "returnByValue": true, "awaitPromise": true}),
        );
        if let Some(e) = r.get("exceptionDetails") {
            panic!("{expr}: {e}");
        }
        r["result"]["value"].clone()
    }

    /// A text on the page, by element id ("" when it has none).
    pub fn text(&mut self, id: &str) -> String {
        self.eval(&format!(
            "(document.getElementById({id:?}) || {{}}).textContent || ''"
        ))
        .as_str()
        .unwrap_or("")
        .to_string()
    }

    /// Polls `f` every 50 ms until it gives Some, at most `n` times.
    pub fn until<T>(
        &mut self,
        n: usize,
        what: &str,
        mut f: impl FnMut(&mut Self) -> Option<T>,
    ) -> T {
        for _ in 0..n {
            if let Some(t) = f(self) {
                return t;
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        panic!("the page never showed {what} (in {n} looks)");
    }

    /// A PNG of the tab as it is drawn.
    pub fn screenshot(&mut self) -> Vec<u8> {
        let r = self.call("Page.captureScreenshot", json!({"format": "png"}));
        base64_decode(r["data"].as_str().unwrap())
    }
}

/// Standard base64 (RFC 4648, with padding), as DevTools sends binary data.
pub fn base64_decode(s: &str) -> Vec<u8> {
    let val = |c: u8| -> u32 {
        match c {
            b'A'..=b'Z' => (c - b'A') as u32,
            b'a'..=b'z' => (c - b'a') as u32 + 26,
            b'0'..=b'9' => (c - b'0') as u32 + 52,
            b'+' => 62,
            b'/' => 63,
            _ => panic!("not base64: {c}"),
        }
    };
    let bytes: Vec<u8> = s.bytes().filter(|c| !c.is_ascii_whitespace()).collect();
    let mut out = Vec::with_capacity(bytes.len() / 4 * 3);
    for chunk in bytes.chunks(4) {
        let pad = chunk.iter().filter(|&&c| c == b'=').count();
        let mut n = 0u32;
        for (i, &c) in chunk.iter().enumerate() {
            n |= if c == b'=' { 0 } else { val(c) } << (18 - 6 * i);
        }
        let b = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
        out.extend_from_slice(&b[..3 - pad]);
    }
    out
}

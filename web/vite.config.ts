/// <reference types="vitest/config" />
import { defineConfig } from "vite";

// The server serves dist/ at "/" (same origin as the API, so the login cookie and the live WebSocket
// need no CORS). `npm run dev` proxies the API to a local `cowalk demo` on port 8000.
export default defineConfig({
  base: "/",
  build: { outDir: "dist", emptyOutDir: true, sourcemap: true, target: "es2022" },
  server: {
    proxy: { "/api": { target: "http://127.0.0.1:8000", ws: true } },
  },
  test: { environment: "jsdom", include: ["src/**/*.test.ts"] },
});

// A person in a real headless chromium: plays four towers, takes the screenshot, then runs a
// three-tower study session (reloading the page in the middle) to its thank-you screen.
// Usage: node build_towers.mjs URL SCREENSHOT.png   (prints a JSON report as its last line)
import { chromium } from "playwright-core";

const [url, screenshot] = process.argv.slice(2);
const browser = await chromium.launch({
  executablePath: "/usr/bin/chromium",
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run"],
});
const report = { play_towers: [], play_rewards: [], study_towers: [], thanks: false };
try {
  const page = await browser.newPage({ viewport: { width: 900, height: 900 } });
  page.on("pageerror", (error) => { throw error; });
  page.on("dialog", (dialog) => dialog.accept());

  // The blocks on the table, closest to the person first.
  async function closestFirst() {
    const blocks = await page.$$eval("#table .block", (els) =>
      els.map((el) => ({ name: el.dataset.block, distance: Number(el.dataset.distance) })));
    return blocks.sort((a, b) => b.distance - a.distance).map((b) => b.name);
  }

  // Click the blocks in `order` (bottom first), submit, and wait for the next table.
  async function build(order) {
    const before = await page.textContent("#counter");
    for (const name of order) await page.click(`#table .block[data-block="${name}"]`);
    const placed = await page.$$eval("#tower .slot.filled", (els) => els.map((el) => el.dataset.placed));
    if (JSON.stringify(placed) !== JSON.stringify(order)) throw new Error(`tower shows ${placed}, built ${order}`);
    await page.click("#submit");
    await page.waitForFunction((text) => {
      const thanks = !document.getElementById("thanks").hidden;
      return thanks || document.getElementById("counter").textContent !== text;
    }, before);
    return order;
  }

  await page.goto(url);
  await page.waitForSelector("#start:not([hidden])");
  await page.click("#play");
  await page.waitForSelector("#game:not([hidden]) #table .block");
  for (let i = 0; i < 4; i++) {
    report.play_towers.push(await build(await closestFirst()));  // bottom up: the closest at the bottom
  }
  await page.waitForSelector("#plot-wrap:not([hidden]) circle");
  report.play_rewards = await page.$$eval("#plot circle title", (els) =>
    els.map((el) => Number(el.textContent.split(": ")[1])));
  if (report.play_rewards.length !== 4) throw new Error(`the plot shows ${report.play_rewards.length} towers`);
  // Half a tower on the table for the picture, once the blocks have slid into place.
  await page.waitForTimeout(900);
  const next = await closestFirst();
  await page.click(`#table .block[data-block="${next[0]}"]`);
  await page.click(`#table .block[data-block="${next[1]}"]`);
  await page.waitForTimeout(400);  // the placed blocks fade on the table
  await page.screenshot({ path: screenshot, fullPage: true });
  await page.click("#clear");

  // A study session: participant P-e2e, three towers, top down (the closest at the top).
  await page.click("#leave");
  await page.waitForSelector("#start:not([hidden])");
  await page.fill("#participant", "P-e2e");
  await page.selectOption("#condition", "transfer");
  await page.fill("#dynamics", "top-down");
  await page.fill("#interactions", "3");
  await page.click("#study");
  await page.waitForSelector("#game:not([hidden]) #table .block");
  report.study_towers.push(await build((await closestFirst()).reverse()));
  await page.reload();  // the page forgets everything but the token: the server says where we are
  await page.waitForSelector("#game:not([hidden]) #table .block");
  const counter = await page.textContent("#counter");
  if (counter !== "Tower 2 of 3") throw new Error(`after a reload the page shows "${counter}"`);
  if (!(await page.isHidden("#plot-wrap"))) throw new Error("a study participant sees the rewards");
  for (let i = 0; i < 2; i++) report.study_towers.push(await build((await closestFirst()).reverse()));
  await page.waitForSelector("#thanks:not([hidden])");
  report.thanks = (await page.textContent("#thanks h2")).includes("Thank you");
} finally {
  await browser.close();
}
console.log(JSON.stringify(report));

// The web UI's Users page (#users, admin only): accounts, roles, passwords, every active session;
// and any user's own sessions (the header's "My sessions").
// A classic script: it shares app.js's globals (index.html loads app.js first, main.js last).
'use strict';

async function loadUsers() {
  const { users } = await api('GET', '/api/users');
  const body = $('users-table').tBodies[0];
  body.replaceChildren();
  const admins = users.filter((u) => u.role === 'admin').length;
  for (const u of users) {
    const password = el('input', { type: 'password', autocomplete: 'new-password', minlength: '8', id: `user-password-${u.user}`, placeholder: 'at least 8 characters' });
    const change = el('button', { type: 'button', id: `user-password-set-${u.user}`, onclick: async () => {
      if (password.value.length < 8) return say('a password has at least 8 characters', true);
      if (await attempt(() => api('PUT', `/api/users/${encodeURIComponent(u.user)}/password`, { password: password.value }), `password of ${u.user} changed`)) {
        if (u.user === session.user) return start(); // our own sessions ended with it
        loadUsers();
      }
    } }, 'Change password');
    const lastAdmin = u.role === 'admin' && admins <= 1;
    const remove = el('button', { type: 'button', id: `user-delete-${u.user}`, onclick: async () => {
      if (!window.confirm(`Delete the user ${u.user}?`)) return;
      if (await attempt(() => api('DELETE', `/api/users/${encodeURIComponent(u.user)}`), `${u.user} deleted`)) loadUsers();
    } }, 'Delete');
    if (lastAdmin) { remove.disabled = true; remove.title = 'the last admin cannot be deleted'; }
    const role = el('select', { id: `user-role-${u.user}`, 'aria-label': `role of ${u.user}`, onchange: async () => {
      const next = role.value;
      if (!window.confirm(`Make ${u.user} ${next === 'admin' ? 'an admin' : 'a viewer'}?`)) { role.value = u.role; return; }
      const done = await attempt(() => api('PUT', `/api/users/${encodeURIComponent(u.user)}/role`, { role: next }), `${u.user} is now ${next}`);
      if (done && u.user === session.user) return start(); // our own rights changed
      loadUsers();
    } }, el('option', { value: 'viewer' }, 'viewer'), el('option', { value: 'admin' }, 'admin'));
    role.value = u.role;
    if (lastAdmin) { role.disabled = true; role.title = 'the last admin cannot be made a viewer: make another user admin first'; }
    body.append(el('tr', { 'data-user': u.user }, el('td', {}, u.user), el('td', {}, role),
      el('td', {}, new Date(u.created_ms).toISOString().replace('T', ' ').slice(0, 19)), el('td', {}, password, ' ', change), el('td', {}, remove)));
  }
  await loadSessions();
}

const localTime = (ms) => new Date(ms).toLocaleString(undefined, { hour12: false });

// One session's row: when, where from, which browser, and its End button. Ending our own
// current session is logging out.
function sessionRow(s, withUser, reload) {
  const end = el('button', { type: 'button', class: 'session-end', onclick: async () => {
    const whose = s.current ? 'this session (you will be logged out)' : `the session of ${s.user} from ${s.client || 'an unknown address'}`;
    if (!window.confirm(`End ${whose}?`)) return;
    const done = await attempt(() => api('DELETE', `/api/sessions/${encodeURIComponent(s.id)}`), 'session ended');
    if (done && done.current) return start();
    if (done) reload();
  } }, s.current ? 'End (this one)' : 'End');
  const cells = [el('td', {}, localTime(s.created_ms)), el('td', {}, localTime(s.last_seen_ms)), el('td', {}, s.client || '-'),
    el('td', { class: 'agent' }, s.user_agent || '-'), el('td', {}, end)];
  if (withUser) cells.unshift(el('td', {}, s.user + (s.current ? ' (this session)' : '')));
  return el('tr', { 'data-session': s.id, 'data-user': s.user }, ...cells);
}

async function loadSessions() {
  const { sessions } = await api('GET', '/api/sessions');
  const body = $('sessions-table').tBodies[0];
  body.replaceChildren(...sessions.map((s) => sessionRow(s, true, () => attempt(loadSessions))));
}

async function loadMySessions() {
  const { sessions } = await api('GET', '/api/auth/sessions');
  const body = $('my-sessions-table').tBodies[0];
  body.replaceChildren(...sessions.map((s) => sessionRow(s, false, () => attempt(loadMySessions))));
  $('my-sessions-end-others').disabled = sessions.length < 2;
}

$('my-sessions-open').addEventListener('click', () => { $('my-sessions').hidden = false; attempt(loadMySessions); });
$('my-sessions-close').addEventListener('click', () => { $('my-sessions').hidden = true; });
$('my-sessions-end-others').addEventListener('click', async () => {
  const r = await attempt(() => api('POST', '/api/auth/sessions/end-others', {}), (x) => `${x.ended} other session(s) ended`);
  if (r) { attempt(loadMySessions); if (current === 'users' && session.role === 'admin') attempt(loadSessions); }
});

$('user-add-form').addEventListener('submit', async (ev) => {
  ev.preventDefault();
  const user = $('user-add-name').value, role = $('user-add-role').value;
  if (await attempt(() => api('POST', '/api/users', { user, password: $('user-add-password').value, role }), `${role} ${user} added`)) {
    $('user-add-form').reset();
    loadUsers();
  }
});
loaders.users = () => {
  if (session.role !== 'admin') {
    $('users-table').tBodies[0].replaceChildren();
    $('sessions-table').tBodies[0].replaceChildren();
    return say('only an admin manages users', true);
  }
  return attempt(loadUsers);
};

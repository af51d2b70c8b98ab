/* om_uart.h - interrupt-driven USART byte streams with ring buffers (STM32F4; DMA optional on
 * real boards and not used: QEMU has none). One writer and one reader per port; the interrupt
 * fills the receive ring and drains the transmit ring. */
#ifndef OMNI_OM_UART_H
#define OMNI_OM_UART_H

#include <stddef.h>
#include <stdint.h>

#include "om_board_types.h"

/** Receive ring per port (bytes, power of two): a whole z-serial frame (1.5 KB) and more. */
#ifndef OM_UART_RX_RING
#define OM_UART_RX_RING 2048u
#endif
#ifndef OM_UART_TX_RING
#define OM_UART_TX_RING 1024u
#endif
_Static_assert((OM_UART_RX_RING & (OM_UART_RX_RING - 1u)) == 0u, "RX ring: power of two");
_Static_assert((OM_UART_TX_RING & (OM_UART_TX_RING - 1u)) == 0u, "TX ring: power of two");

/**
 * Bring USART number `usart` (1, 2 or 6) up at baud, 8N1, on pins tx/rx, receive interrupt on.
 * @return 0, or -1 for a USART this port does not have
 */
int om_uart_open(uint8_t usart, uint32_t baud, om_pin_t tx, om_pin_t rx);

/** Queue up to n bytes; returns how many fit (0 when the ring is full). Never blocks. */
size_t om_uart_write(uint8_t usart, const uint8_t *p, size_t n);

/** Take up to cap received bytes; returns how many. Never blocks. */
size_t om_uart_read(uint8_t usart, uint8_t *p, size_t cap);

/** Bytes received but not read yet. */
size_t om_uart_rx_pending(uint8_t usart);

/** Board time (ns) at which the newest received byte arrived (0: none yet). */
int64_t om_uart_rx_time(uint8_t usart);

/** Receive overruns (hardware ORE, or the ring full: the byte is lost). */
uint32_t om_uart_overruns(uint8_t usart);

#endif /* OMNI_OM_UART_H */
